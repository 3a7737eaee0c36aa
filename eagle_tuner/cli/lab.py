"""`eagle-tuner lab init`: a lab's router config, one login per vehicle and per group, their configs, instructions.

    eagle-tuner lab init --groups g1,g2 --vehicles g1:v1,v2 g2:v3 -o lab/

writes (passwords from `secrets`, files with secrets readable by their owner only)::

    lab/router.json5         the router: usrpwd + access control per login (link/lab.py)
    lab/credentials.txt      user:password, one line per login (the router's dictionary)
    lab/vehicles/<v>.json5   vehicle v's client config (its own login)
    lab/tuners/<g>.json5     group g's client config (the group's login)
    lab/viewer.json5         a read-only login (staff): every vehicle's telemetry, no pushes
    lab/INSTRUCTIONS.md      who gets which file, and the commands

An existing non-empty folder is refused (a second run would silently change every password).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from pathlib import Path

from ..link.config import LinkConfig, LinkConfigError, check_endpoint
from ..link.lab import PASSWORD_BYTES, LabPlan, client_config, make_logins, parse_plan, router_config
from . import usage_error

_HEADER = "// written by `eagle-tuner lab init` ({what}); see INSTRUCTIONS.md and docs/lab/README.md\n"


_FOLDERS = {"vehicle": "vehicles", "tuner": "tuners", "viewer": "."}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("lab", help="set up a lab: logins and access control for a router (lab init)")
    lab_sub = p.add_subparsers(dest="lab_command", metavar="ACTION")
    init = lab_sub.add_parser(
        "init",
        help="write the router config, per-group and per-vehicle logins, their configs and instructions",
    )
    init.add_argument(
        "--groups", required=True, metavar="G1,G2", help="the groups of tuners, comma-separated"
    )
    init.add_argument(
        "--vehicles",
        required=True,
        nargs="+",
        metavar="GROUP:V1,V2",
        help="each group's vehicles, e.g. --vehicles g1:v1,v2 g2:v3 (each vehicle in one group)",
    )
    init.add_argument("-o", "--output", required=True, metavar="DIR", help="a new (or empty) folder to write")
    init.add_argument(
        "--router",
        default="tcp/127.0.0.1:7447",
        metavar="ENDPOINT",
        help="where the router listens and the clients connect (default tcp/127.0.0.1:7447; "
        "tls/<lab-ip>:7447 with --allow-remote on a lab network)",
    )
    init.add_argument("--prefix", default="eagle", help="key prefix (default eagle)")
    init.add_argument("--allow-remote", action="store_true", help="allow a --router that is not on 127.0.0.1")
    init.set_defaults(func=run_init)
    p.set_defaults(func=lambda args: _no_action())


def _no_action() -> int:
    raise usage_error("lab: give an action: init")


def _write(path: Path, text: str, *, secret: bool) -> None:
    # Secrets are created 0600 from the start (not chmod-ed after), so no other user ever reads them.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if secret else 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def run_init(args: argparse.Namespace) -> int:
    try:
        LinkConfig(prefix=args.prefix)  # the prefix's own check
        plan = parse_plan(args.groups, args.vehicles, prefix=args.prefix)
        check_endpoint(args.router, field="--router", allow_remote=args.allow_remote)
    except LinkConfigError as e:
        raise usage_error(str(e)) from None
    out = Path(args.output)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise usage_error(
            f"-o = {str(out)!r}: expected a new or empty folder (a second init would change every password)"
        )
    logins = make_logins(plan)
    router_password = secrets.token_urlsafe(PASSWORD_BYTES)  # the router's own (router-to-router links)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "vehicles").mkdir()
        (out / "tuners").mkdir()
    except OSError as e:
        raise usage_error(f"-o = {str(out)!r}: cannot create it ({e.strerror})") from None
    router = router_config(
        plan, listen=args.router, router_password=router_password, dictionary_file="credentials.txt"
    )
    _write(
        out / "router.json5", _HEADER.format(what="router") + json.dumps(router, indent=2) + "\n", secret=True
    )
    _write(out / "credentials.txt", "".join(f"{lg.user}:{lg.password}\n" for lg in logins), secret=True)
    for lg in logins:
        cfg = client_config(lg, connect=args.router, allow_remote=args.allow_remote)
        text = _HEADER.format(what=f"{lg.role} {lg.name}") + json.dumps(cfg, indent=2) + "\n"
        _write(out / _FOLDERS[lg.role] / f"{lg.name}.json5", text, secret=True)
    _write(out / "INSTRUCTIONS.md", _instructions(plan, args), secret=False)
    n_v = len(plan.all_vehicles)
    print(f"lab written to {out}: router.json5, {len(plan.groups)} group login(s), {n_v} vehicle login(s)")
    print(f"next: read {out / 'INSTRUCTIONS.md'}; give each file only to its owner")
    return 0


def _instructions(plan: LabPlan, args: argparse.Namespace) -> str:
    remote = " --allow-remote" if args.allow_remote else ""
    lines = [
        "# Your EAGLE lab (written by `eagle-tuner lab init`)",
        "",
        "Each login may only do its own part (docs/lab/README.md, 'What the access control allows'):",
        "a vehicle speaks only under its own name; a group pushes only to its own vehicles.",
        "",
        "## Who gets which file (hand each out privately; never commit them)",
        "",
        "- the router machine: `router.json5` and `credentials.txt` (keep them together)",
    ]
    for g in plan.groups:
        vs = ", ".join(plan.vehicles_of(g)) or "(no vehicles yet)"
        lines.append(f"- group `{g}` (pushes to {vs}): `tuners/{g}.json5`")
    for v in plan.all_vehicles:
        lines.append(f"- vehicle `{v}`'s companion computer: `vehicles/{v}.json5`")
    lines.append("- lab staff (watch every vehicle, push nothing): `viewer.json5`")
    g0 = plan.groups[0]
    v0 = plan.vehicles_of(g0)[0] if plan.vehicles_of(g0) else plan.all_vehicles[0]
    lines += [
        "",
        "## Commands",
        "",
        "```",
        f"eagle-tuner router --config router.json5{remote}",
        f"eagle-tuner vehicle --zenoh-config vehicles/{v0}.json5 --name {v0}{remote}",
        f"eagle-tuner push --zenoh-config tuners/{g0}.json5 --vehicle {v0} --preset aggressive{remote}",
        f"eagle-tuner app --zenoh-config tuners/{g0}.json5{remote}",
        "```",
        "",
        "A vehicle must run under the name of its login (`--name` = the file's name): any other name is",
        "refused by the router. Adding a vehicle or a group: run `lab init` again into a new folder and",
        "hand out the new files (every password changes).",
        "",
        f"The router listens on `{args.router}`. usrpwd authenticates but does not encrypt: off this",
        "machine use `tls/` endpoints and the TLS block of docs/lab/README.md.",
        "",
    ]
    return "\n".join(lines)
