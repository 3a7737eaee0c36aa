"""What all tabs share on the Zenoh link: one TunerClient, the embedded simulated vehicle, and one
telemetry feed per vehicle (history ring + MCAP recorders), pumped by one thread.

Zenoh's callback threads only post: liveliness and gains/active changes are forwarded to the tabs
(whose handlers only set GUI values), and telemetry goes through the link's bounded ring
(`TelemetryStream`), drained here every `PUMP_S` into a shared history that tabs copy from.
Text from the network reaches the tabs only through app/text.py's `clean` (one bad string must not
disconnect every tab): the
tabs see the client through `PageClient`, which cleans every answer, exception and callback,
and vehicle names that are not clean text are not listed (they could not be shown or addressed).
Where the link goes (scouting off, 127.0.0.1 only: link/config.py): the embedded vehicle listens on
``--sim-listen`` or a free 127.0.0.1 port, registered for this user's own commands
(link/registry.py), so `eagle-tuner push --vehicle sim-1` finds it and another user's app does not.
The tuner session connects to: the endpoints of ``--zenoh-config`` exactly as written, plus
``--connect`` when given; without either, to every vehicle this user runs on this machine (the
registry); and to the embedded vehicle when the session is a peer (a client of a lab router
talks to its router only, so there sim-1 is not linked: `sim_linked`). Without a config file the
tuner session also listens on a registered free port, so a vehicle this user starts later joins.
Nothing adds tcp/127.0.0.1:7447.
"""

from __future__ import annotations

import collections
import os
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from ..core import gainset as gs_mod
from ..core.vehicle_loop import LOOP_HZ
from ..link import LinkConfig, Recorder, TunerClient, VehicleNode, free_loopback_endpoint, registry, tuner
from ..link.airframe import SimulatedAirframe
from ..link.audit import AuditLog, default_path
from ..link.config import LinkConfigError, session_mode
from .push_history import PushHistory
from .text import clean_obj, is_clean

if TYPE_CHECKING:
    from ..core.presets import Preset
    from ..link.stream import TelemetryStream
    from ..link.tuner import PushResult
    from ..protocol.messages import Telemetry, VehicleInfo
    from .options import AppOptions

__all__ = ["LinkHub", "Feed", "PageClient", "Recording", "start_link", "SIM_VEHICLE", "VEHICLE_COMMANDS"]

#: The vehicle commands a panel may send through `LinkHub.command`, by the name the page uses.
VEHICLE_COMMANDS = ("arm", "disarm", "set_reference", "kick")

SIM_VEHICLE = "sim-1"
PUMP_S = 0.03
HISTORY_S = 6.0


class TelemetrySink(Protocol):
    """What a feed writes each sample to (a link.Recorder, the Foxglove bridge, a review recording)."""

    def write_telemetry(self, tm: Telemetry) -> object: ...  # what it returns is not read


class Feed:
    """One vehicle's telemetry as every tab sees it."""

    def __init__(self, stream: TelemetryStream, fs: float = LOOP_HZ):
        self.stream = stream
        self.history: collections.deque = collections.deque(maxlen=int(HISTORY_S * fs))
        self.recorders: set[TelemetrySink] = set()
        self.lock = threading.Lock()

    def snapshot(self) -> list:
        with self.lock:
            return list(self.history)

    def latest(self) -> Telemetry | None:
        return clean_obj(self.stream.latest())

    def attach(self, sink: TelemetrySink, *, history: bool = False) -> None:
        """Give `sink.write_telemetry(tm)` every sample the pump drains from now on; with `history`,
        first the last few seconds the page already has (under the same lock: none lost or doubled)."""
        with self.lock:
            if history:
                for tm in self.history:
                    sink.write_telemetry(tm)
            self.recorders.add(sink)

    def detach(self, sink: TelemetrySink) -> None:
        """Stop feeding `sink`; once this returns the pump writes nothing more to it."""
        with self.lock:
            self.recorders.discard(sink)


class PageClient:
    """The hub's `TunerClient` as the tabs use it: every answer, error and event with its network
    text cleaned (app/text.py), and vehicles whose names are not clean text left out. Each method
    the app uses is written out (typed, and nothing of the client reached by accident)."""

    def __init__(self, client: TunerClient):
        self._client = client
        self.prefix: str = client.prefix  #: the key prefix of the link (recorders, Foxglove)

    @property
    def audit(self) -> AuditLog | None:
        """The app's audit log (what it sent), or None."""
        return self._client.audit

    # -- answers and errors, cleaned ---------------------------------------------------------------
    def info(self, name: str, *, timeout: float = 1.0) -> VehicleInfo:
        return _cleaned(self._client.info, name, timeout=timeout)

    def active_gains(self, name: str, *, timeout: float = 1.0, refresh: bool = True) -> dict | None:
        return _cleaned(self._client.active_gains, name, timeout=timeout, refresh=refresh)

    def push(
        self, name: str, gainset: dict, *, timeout: float = 2.0, retries: int = 2, source: str | None = None
    ) -> PushResult:
        return _cleaned(self._client.push, name, gainset, timeout=timeout, retries=retries, source=source)

    def revert(
        self, name: str, *, timeout: float = 2.0, retries: int = 2, source: str | None = None
    ) -> PushResult:
        return _cleaned(self._client.revert, name, timeout=timeout, retries=retries, source=source)

    def last_known_good(self, name: str) -> dict | None:
        return _cleaned(self._client.last_known_good, name)

    def command(
        self, name: str, cmd: str, *, timeout: float = 1.0, audit_source: str | None = None, **fields: Any
    ) -> dict:
        return _cleaned(self._client.command, name, cmd, timeout=timeout, audit_source=audit_source, **fields)

    def arm(self, name: str, *, audit_source: str | None = None) -> dict:
        return _cleaned(self._client.arm, name, audit_source=audit_source)

    def disarm(self, name: str, *, audit_source: str | None = None) -> dict:
        return _cleaned(self._client.disarm, name, audit_source=audit_source)

    def set_reference(self, name: str, q_ref: Iterable[float]) -> dict:
        return _cleaned(self._client.set_reference, name, q_ref)

    def kick(
        self,
        name: str,
        torque: Iterable[float],
        duration: float,
        *,
        audit_source: str | None = None,
    ) -> dict:
        return _cleaned(self._client.kick, name, torque, duration, audit_source=audit_source)

    # -- vehicles, their names clean ---------------------------------------------------------------
    def vehicles(self) -> list[str]:
        return [n for n in self._client.vehicles() if is_clean(n)]

    def query_vehicles(self, timeout: float = 1.0) -> list[str]:
        return [n for n in self._client.query_vehicles(timeout) if is_clean(n)]

    def wait_for_vehicle(self, name: str, timeout: float = 5.0, *, alive: bool = True) -> bool:
        return self._client.wait_for_vehicle(name, timeout, alive=alive)

    def on_vehicles_changed(self, callback: Callable[[str, bool], None]) -> None:
        def forward(name: str, alive: bool) -> None:
            if is_clean(name):
                callback(name, alive)

        self._client.on_vehicles_changed(forward)

    def on_gains_changed(self, callback: Callable[[str, dict], None]) -> None:
        def forward(name: str, gs: dict) -> None:
            if is_clean(name):
                callback(name, clean_obj(gs))

        self._client.on_gains_changed(forward)

    # -- telemetry and lifetime (no text of the network in them) -----------------------------------
    def subscribe_telemetry(self, name: str, *, capacity: int = 4096) -> TelemetryStream:
        return self._client.subscribe_telemetry(name, capacity=capacity)

    def connected(self) -> bool:
        """Whether the tuner's session has a link (a router or a peer)."""
        return self._client.connected()

    def close(self) -> None:
        self._client.close()


R = TypeVar("R")


def _cleaned(fn: Callable[..., R], *args: Any, **kwargs: Any) -> R:
    """`fn(*args, **kwargs)` with the text of its answer, or of the exception it raises, cleaned."""
    try:
        return clean_obj(fn(*args, **kwargs))
    except Exception as e:
        raise clean_obj(e)  # noqa: B904 - the same exception, its text made safe


@dataclass(frozen=True)
class Recording:
    """An MCAP recording in progress (`LinkHub.start_recording`): its recorder, file and vehicle."""

    recorder: Recorder
    path: str
    vehicle: str
    started: float  #: wall-clock time (s since the epoch) of the start


class LinkListener(Protocol):
    """A tab as the hub tells it of the link (app/tab.py's Tab)."""

    def on_link_event(self, kind: str, name: str, data: Any) -> None: ...


class HubHost(Protocol):
    """What the hub uses of the app (server.Shared; a Protocol: the server's warm-up starts the hub)."""

    @property
    def options(self) -> AppOptions: ...
    @property
    def preset(self) -> Preset: ...
    def each_tab(self) -> Sequence[LinkListener]: ...


class LinkHub:
    def __init__(self, shared: HubHost):
        opts = shared.options
        self.shared = shared
        self.node: VehicleNode | None = None
        self.sim_endpoint: str | None = None  #: where the embedded vehicle listens
        self.sim_linked = False  #: the page's session reaches the embedded vehicle (module doc)
        self.registry_note = ""  #: why this app's sessions are not registered, if they are not
        self._registrations: list[registry.Registration] = []
        if opts.sim_vehicle:
            p = shared.preset
            d = p.design()
            initial = gs_mod.build(d, preset=p.meta.name, author="embedded vehicle")

            def node_on(ep: str) -> VehicleNode:
                node = VehicleNode(
                    SimulatedAirframe(p.params, fs=d.fs, seed=0),
                    initial,
                    name=SIM_VEHICLE,
                    link=LinkConfig(listen=(ep,)),
                )
                return node.start()

            self.node, self.sim_endpoint = _on_free_port(node_on, opts.sim_listen)
            self._register("vehicle", self.sim_endpoint, SIM_VEHICLE)
        file = opts.zenoh_config
        if opts.connect is not None:
            connect = list(opts.connect)
        elif file is None:
            # This user's vehicles, started before us; not another app's sim-1 beside our own (two
            # sessions under one name: neither would be believed).
            own = {SIM_VEHICLE} if opts.sim_vehicle else set()
            connect = [
                e.endpoint
                for e in registry.entries("vehicle")
                if e.name not in own and e.endpoint != self.sim_endpoint
            ]
        else:
            connect = []  # the file's endpoints, as written
        base = LinkConfig(connect=tuple(connect), allow_remote=opts.allow_remote, config_file=file)
        if self.sim_endpoint is not None and session_mode(base) == "peer":
            connect = [self.sim_endpoint] + [c for c in connect if c != self.sim_endpoint]
            self.sim_linked = True
        if file is None:
            # Listen too, registered, so that a vehicle this user starts later connects to us.
            def client_on(ep: str) -> TunerClient:
                return TunerClient(
                    base.with_(connect=tuple(connect), listen=(ep,)),
                    audit=AuditLog(default_path("app")),
                    source="app",
                )

            client, tuner_ep = _on_free_port(client_on, None)
            self._register("tuner", tuner_ep, "")
        else:
            client = TunerClient(
                base.with_(connect=tuple(connect)), audit=AuditLog(default_path("app")), source="app"
            )
        # the audit log keeps what this app sent; the page's push history is self.history
        self.client = PageClient(client)

        self.history = PushHistory()  #: which set was active on each vehicle when, pushed by whom
        self._feeds: dict[str, Feed] = {}
        self._infos: dict[str, VehicleInfo] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.client.on_vehicles_changed(self._on_vehicles)
        self.client.on_gains_changed(self._on_gains)
        self._pump = threading.Thread(target=self._run, name="eagle-telemetry-pump", daemon=True)
        self._pump.start()
        self.foxglove: Any = None  #: app/foxglove_feed.LiveFoxglove with the --foxglove option
        self.foxglove_error: str | None = None  #: why it is not serving (its port taken...)
        if opts.foxglove is not None:
            self._start_foxglove(opts.foxglove, opts.allow_remote)

    def _start_foxglove(self, address: str, allow_remote: bool) -> None:
        # lazy: the Foxglove SDK costs ~0.1 s to import (-X importtime, 2026-12-21), only with --foxglove
        from ..link.foxglove_live import FoxgloveError, parse_address
        from .foxglove_feed import LiveFoxglove

        try:
            host, port = parse_address(address, allow_remote=allow_remote)
            own = (self.node.name,) if self.node is not None else ()
            self.foxglove = LiveFoxglove(self, host, port, allow_remote=allow_remote, vehicles=own)
        except FoxgloveError as e:  # the link works without it: said where the app announces itself
            self.foxglove_error = str(e)

    # -- Zenoh threads: forward only -------------------------------------------------------------
    def _on_vehicles(self, name: str, alive: bool) -> None:
        if not alive:
            with self._lock:
                self._infos.pop(name, None)
        for tab in self.shared.each_tab():
            tab.on_link_event("vehicles", name, alive)

    def _on_gains(self, name: str, gainset: dict) -> None:
        self.history.observe(name, gainset)  # before the tabs hear of it, so their refresh shows it
        for tab in self.shared.each_tab():
            tab.on_link_event("gains", name, gainset)

    # -- queries (pool threads) --------------------------------------------------------------------
    def vehicles(self) -> list[str]:
        return self.client.vehicles()

    def info(self, name: str) -> VehicleInfo | None:
        """The vehicle's VehicleInfo (cached while it stays alive); None if it does not answer."""
        with self._lock:
            cached = self._infos.get(name)
        if cached is not None:
            return cached
        try:
            info = self.client.info(name, timeout=1.0)
        except (tuner.Unreachable, ValueError):
            return None
        with self._lock:
            self._infos[name] = info
        return info

    def refresh_info(self, name: str) -> VehicleInfo | None:
        """The vehicle's VehicleInfo asked afresh (its model id changes on a ``set_model``), kept as
        the cached one; None if it does not answer (the cache is then left as it was)."""
        try:
            info = self.client.info(name, timeout=1.0)
        except (tuner.Unreachable, ValueError):
            return None
        with self._lock:
            self._infos[name] = info
        return info

    def feed(self, name: str) -> Feed:
        with self._lock:
            f = self._feeds.get(name)
            if f is None:
                f = Feed(self.client.subscribe_telemetry(name, capacity=4096))
                self._feeds[name] = f
            return f

    # -- operations for the panels (pool threads) ---------------------------------------------------
    def active_gains(self, name: str, *, refresh: bool = False, timeout: float = 1.0) -> dict | None:
        """The vehicle's active GainSet: the link's cache, or asked for when `refresh`."""
        return self.client.active_gains(name, refresh=refresh, timeout=timeout)

    def last_known_good(self, name: str) -> dict | None:
        """The set `revert` would put back (the one active before this app's last applied push)."""
        return self.client.last_known_good(name)

    # Any: each command's own fields (q_ref, torque, duration), checked by the client's call.
    def command(self, name: str, cmd: str, *, source: str | None = None, **fields: Any) -> dict:
        """Send one of `VEHICLE_COMMANDS`; returns the ack; raises CommandRejected / Unreachable / ValueError.
        ``source`` (e.g. "tab:3") is who sent it in the app's audit log (arm, disarm, kick)."""
        client = self.client
        if cmd == "arm":
            return client.arm(name, audit_source=source)
        if cmd == "disarm":
            return client.disarm(name, audit_source=source)
        if cmd == "set_reference":  # a stream, not audited
            return client.set_reference(name, fields["q_ref"])
        if cmd == "kick":
            return client.kick(name, fields["torque"], fields["duration"], audit_source=source)
        raise ValueError(f"command = {cmd!r} refused: expected one of {', '.join(VEHICLE_COMMANDS)}")

    def push(
        self,
        name: str,
        gs: dict,
        *,
        by: str,
        source: str | None = None,
        timeout: float = 2.0,
        retries: int = 2,
    ) -> PushResult:
        """Push `gs` to `name`, noted in the push history as done `by` (e.g. "tab 3") and in the
        app's audit log as sent by `source` (e.g. "tab:3"; default the client's, "app"); a PushResult."""
        self.history.expect(name, gs, by)
        try:
            return self.client.push(name, gs, timeout=timeout, retries=retries, source=source)
        finally:
            self.history.done(name, gs)

    def revert(
        self, name: str, good: dict, *, by: str, source: str | None = None, timeout: float = 2.0
    ) -> PushResult:
        """Put the last known good set `good` back on `name`, noted as done `by` (audit: `source`)."""
        self.history.expect(name, good, by)
        try:
            return self.client.revert(name, timeout=timeout, source=source)
        finally:
            self.history.done(name, good)

    def set_model(
        self, name: str, params: dict, *, source: str, new_id: str, by: str, audit_source: str | None = None
    ) -> dict:
        """Send ``set_model`` with `params` (Parameters.as_dict) to `name`; the push history then
        notes the model change as done `by` (e.g. "tab 3"), the audit log as sent by `audit_source`.
        `new_id` is the model id this app expects (the vehicle's ack may name another
        implementation's); returns the ack; raises CommandRejected / Unreachable / ValueError."""
        self.history.expect_model(name, new_id, by, params)
        try:
            ack = self.client.command(
                name, "set_model", params=params, source=source, timeout=2.0, audit_source=audit_source
            )
            announced = ack.get("model_id")
            got = announced if isinstance(announced, str) else new_id
            if got != new_id:  # another implementation's id: attribute that one to this tab
                self.history.expect_model(name, got, by, params)
            self.history.observe_model(name, got, f"set_model: {source}")
        finally:
            self.history.model_done(name, new_id)
        self.refresh_info(name)
        return {**ack, "model_id": got}

    def pushes(self, name: str) -> list:
        """The push history of `name` (push_history.HistoryEntry), oldest first."""
        return self.history.entries(name)

    def models(self, name: str) -> list:
        """The model updates seen on `name` (push_history.ModelEntry), oldest first."""
        return self.history.models(name)

    def sent_params(self) -> list[tuple[str, dict]]:
        """(model id, parameters) of every model update this app sent, newest first."""
        return self.history.sent_params()

    def note_active(self, name: str, gainset: dict | None) -> None:
        """The set `name` runs, as a panel saw it first (the push history's first entry)."""
        self.history.seed(name, gainset)

    def note_model(self, name: str, model_id: str, source: str = "", *, updates: int | None = None) -> None:
        """The model `name` announces now (from its info): a change becomes a push-history entry."""
        self.history.observe_model(name, model_id, source, updates=updates)

    def start_recording(self, name: str) -> Recording:
        """Record `name`'s telemetry (and its active set first) to a new temporary MCAP file."""
        fd, path = tempfile.mkstemp(prefix=f"eagle-{name}-", suffix=".mcap")
        os.close(fd)
        rec = Recorder(path, prefix=self.client.prefix, metadata={"vehicle": name})
        active = self.active_gains(name)
        if active:
            rec.write_gains(name, active)
        self.feed(name).attach(rec)
        return Recording(rec, path, name, time.time())

    def stop_recording(self, recording: Recording) -> None:
        """Stop feeding the recording and close its file (which the caller then owns)."""
        self.feed(recording.vehicle).detach(recording.recorder)
        recording.recorder.close()

    # -- the pump --------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(PUMP_S):
            with self._lock:
                feeds = list(self._feeds.values())
            for f in feeds:
                items = f.stream.drain()
                if not items:
                    continue
                items = [clean_obj(tm) for tm in items]  # the same objects unless a string was bad
                with f.lock:  # under the lock: a tab closing its recorder waits for this write
                    f.history.extend(items)
                    for rec in list(f.recorders):
                        try:
                            for tm in items:
                                rec.write_telemetry(tm)
                        except Exception:  # a failed recorder is dropped, telemetry goes on
                            f.recorders.discard(rec)

    def _register(self, role: registry.Role, endpoint: str, name: str) -> None:
        try:
            self._registrations.append(registry.register(role, endpoint, name=name))
        except OSError as e:  # a read-only home: the app runs on, the CLI then needs --connect
            self.registry_note = f"not registered in {registry.run_dir()} ({e.strerror or e})"

    def close(self) -> None:
        if self.foxglove is not None:
            self.foxglove.close()
        self._stop.set()
        self._pump.join(timeout=2.0)
        for r in self._registrations:
            r.close()
        try:
            self.client.close()
        finally:
            if self.node is not None:
                self.node.close()


def _on_free_port(start: Callable[[str], R], wanted: str | None, tries: int = 3) -> tuple[R, str]:
    """(start(endpoint), endpoint): on ``wanted``, else on a free 127.0.0.1 port, another one if
    the port picked was taken before we bound it."""
    if wanted is not None:
        return start(wanted), wanted
    for attempt in range(tries):
        ep = free_loopback_endpoint()
        try:
            return start(ep), ep
        except LinkConfigError:
            if attempt == tries - 1:
                raise
    raise AssertionError("unreachable")


def start_link(shared: HubHost) -> LinkHub:
    return LinkHub(shared)
