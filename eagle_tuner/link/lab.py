"""A lab's identities and access rules (docs/lab/README.md), built as plain data; `cli/lab.py` writes them.

One login per vehicle (``vehicle-<name>``) and one per group of tuners (``tuner-<group>``), each with a
random password from `secrets`. The router's access control (Zenoh's ``access_control``, default
deny, subjects by username) then says, per login, exactly what it may send and receive:

- vehicle ``v``: put ``telemetry`` and ``gains/active``, declare the ``info``/``gains``/``cmd``
  queryables and reply on them, declare the ``alive`` token -- all under ``<prefix>/v/`` only, so a
  vehicle's login cannot speak for another vehicle (nor for a name nobody has, ``ghost-9``);
- group ``g``: query (push, read gains, info, commands) and receive telemetry, replies and
  liveliness of ``g``'s vehicles only; it may subscribe with wildcards (the tuner watches
  ``<prefix>/*/alive``) because the router filters what it delivers, key by key, on egress.

Zenoh checks a message's key against a rule by inclusion: a rule on ``eagle/v1/**`` covers a put on
``eagle/v1/telemetry`` but not a subscription on ``eagle/*/alive``; hence the wildcard keys below
appear only for subscriptions and liveliness queries, whose deliveries are filtered again on egress.
"""

from __future__ import annotations

import re
import secrets
from collections.abc import Callable
from dataclasses import dataclass

from ..protocol.messages import Keys
from .config import DEFAULT_PREFIX, LinkConfigError, check_endpoint

__all__ = [
    "LabPlan",
    "Login",
    "PASSWORD_BYTES",
    "parse_plan",
    "make_logins",
    "router_config",
    "client_config",
    "vehicle_user",
    "tuner_user",
    "VIEWER_USER",
]

#: a read-only login for the lab's staff: sees every vehicle's telemetry, tokens and active gains,
#: can query nothing (so it pushes and commands nothing)
VIEWER_USER = "viewer"

#: random bytes per generated password: 128 bits of entropy (token_urlsafe: 22 characters)
PASSWORD_BYTES = 16
_NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def vehicle_user(name: str) -> str:
    return f"vehicle-{name}"


def tuner_user(group: str) -> str:
    return f"tuner-{group}"


@dataclass(frozen=True)
class LabPlan:
    """Which vehicles belong to which group. ``groups`` keeps the user's order; each vehicle is in one group."""

    groups: tuple[str, ...]
    vehicles: tuple[tuple[str, tuple[str, ...]], ...]  #: (group, its vehicles) in the order of ``groups``
    prefix: str = DEFAULT_PREFIX

    def vehicles_of(self, group: str) -> tuple[str, ...]:
        return dict(self.vehicles).get(group, ())

    @property
    def all_vehicles(self) -> tuple[str, ...]:
        return tuple(v for _, vs in self.vehicles for v in vs)


@dataclass(frozen=True)
class Login:
    user: str
    password: str
    role: str  #: "vehicle", "tuner" or "viewer"
    name: str  #: the vehicle's or the group's name


def _check_name(field: str, value: str) -> str:
    if not _NAME_RE.match(value):
        raise LinkConfigError(field, value, "1 to 64 characters of [A-Za-z0-9_-]")
    return value


def parse_plan(groups: str, vehicles: list[str], *, prefix: str = DEFAULT_PREFIX) -> LabPlan:
    """``groups`` like ``"g1,g2"``; ``vehicles`` like ``["g1:v1,v2", "g2:v3"]``. Raises LinkConfigError."""
    names = [g.strip() for g in groups.split(",")] if groups.strip() else []
    if not names:
        raise LinkConfigError("--groups", groups, "a comma-separated list of group names, e.g. g1,g2")
    for g in names:
        _check_name("--groups", g)
    if len(set(names)) != len(names):
        raise LinkConfigError("--groups", groups, "each group named once")
    owner: dict[str, str] = {}
    by_group: dict[str, list[str]] = {g: [] for g in names}
    for item in vehicles:
        group, sep, rest = item.partition(":")
        if not sep or not rest:
            raise LinkConfigError("--vehicles", item, "GROUP:VEHICLE[,VEHICLE...], e.g. g1:v1,v2")
        if group not in by_group:
            raise LinkConfigError("--vehicles", item, f"a group given in --groups ({', '.join(names)})")
        for v in rest.split(","):
            _check_name("--vehicles", v)
            if v in owner:
                raise LinkConfigError("--vehicles", v, f"each vehicle in one group (already in {owner[v]})")
            owner[v] = group
            by_group[group].append(v)
    if not owner:
        raise LinkConfigError("--vehicles", vehicles, "at least one GROUP:VEHICLE")
    return LabPlan(groups=tuple(names), vehicles=tuple((g, tuple(by_group[g])) for g in names), prefix=prefix)


def make_logins(plan: LabPlan, *, password: Callable[[], str] | None = None) -> list[Login]:
    """One login per vehicle and per group; ``password()`` defaults to `secrets.token_urlsafe`."""
    gen = password or (lambda: secrets.token_urlsafe(PASSWORD_BYTES))
    out = [Login(tuner_user(g), gen(), "tuner", g) for g in plan.groups]
    out += [Login(vehicle_user(v), gen(), "vehicle", v) for v in plan.all_vehicles]
    out.append(Login(VIEWER_USER, gen(), "viewer", VIEWER_USER))
    return out


def _vehicle_rules(prefix: str, v: str) -> list[dict]:
    k, every = Keys(prefix, v), Keys(prefix, "*")
    return [
        {  # what vehicle v sends in: only under its own name
            "id": f"vehicle-{v}-out",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["put", "declare_queryable", "reply", "liveliness_token"],
            "key_exprs": [k.telemetry, k.gains_active, k.info, k.gains, k.cmd, k.alive],
        },
        {  # what it receives: queries to it, and the subscriptions that make its publishers send
            "id": f"vehicle-{v}-in",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["query"],
            "key_exprs": [k.info, k.gains, k.cmd],
        },
        {
            "id": f"vehicle-{v}-subs",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["declare_subscriber"],
            "key_exprs": [k.telemetry, k.gains_active, every.gains_active, every.telemetry],
        },
    ]


def _watched(prefix: str) -> list[str]:
    """The keys a wildcard watcher (a tuner's vehicle list, the viewer) subscribes to."""
    every = Keys(prefix, "*")
    return [every.alive, every.gains_active, every.telemetry]


def _group_rules(prefix: str, g: str, vehicles: tuple[str, ...]) -> list[dict]:
    rules = [
        {  # wildcard subscriptions and liveliness queries: what they deliver is filtered below
            "id": f"tuner-{g}-watch",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": _watched(prefix),
        }
    ]
    if vehicles:
        own = [Keys(prefix, v) for v in vehicles]
        rules += [
            {  # push, read gains, info and commands: the group's vehicles only
                "id": f"tuner-{g}-out",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["query"],
                "key_exprs": [key for k in own for key in (k.info, k.gains, k.cmd)],
            },
            {  # delivered to the group: its vehicles' telemetry, active gains, replies and tokens
                "id": f"tuner-{g}-in",
                "permission": "allow",
                "flows": ["egress"],
                "messages": ["put", "reply", "liveliness_token"],
                "key_exprs": [
                    key for k in own for key in (k.telemetry, k.gains_active, k.info, k.gains, k.cmd, k.alive)
                ],
            },
        ]
    return rules


def _viewer_rules(prefix: str) -> list[dict]:
    watched = _watched(prefix)
    return [
        {
            "id": "viewer-watch",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": watched,
        },
        {
            "id": "viewer-in",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put", "liveliness_token"],
            "key_exprs": watched,
        },
    ]


def router_config(plan: LabPlan, *, listen: str, router_password: str, dictionary_file: str) -> dict:
    """The router's Zenoh config (json; json5 is a superset). ``listen`` is checked (loopback unless remote)."""
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for g in plan.groups:
        rs = _group_rules(plan.prefix, g, plan.vehicles_of(g))
        rules += rs
        subjects.append({"id": f"group-{g}", "usernames": [tuner_user(g)]})
        policies.append({"id": f"group-{g}", "rules": [r["id"] for r in rs], "subjects": [f"group-{g}"]})
    for v in plan.all_vehicles:
        rs = _vehicle_rules(plan.prefix, v)
        rules += rs
        subjects.append({"id": f"vehicle-{v}", "usernames": [vehicle_user(v)]})
        policies.append({"id": f"vehicle-{v}", "rules": [r["id"] for r in rs], "subjects": [f"vehicle-{v}"]})
    viewer = _viewer_rules(plan.prefix)
    rules += viewer
    subjects.append({"id": "viewers", "usernames": [VIEWER_USER]})
    policies.append({"id": "viewers", "rules": [r["id"] for r in viewer], "subjects": ["viewers"]})
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "auth": {
                "usrpwd": {"user": "router", "password": router_password, "dictionary_file": dictionary_file}
            }
        },
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        },
    }


def client_config(login: Login, *, connect: str, allow_remote: bool = False) -> dict:
    """A vehicle's or a group's client config: logs in as ``login`` at the router ``connect``."""
    check_endpoint(connect, field="--router", allow_remote=allow_remote)
    return {
        "mode": "client",
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": login.user, "password": login.password}}},
    }
