"""Shared pieces of the link tests: loopback endpoints, real vehicle nodes and processes, cleanup.

Everything binds 127.0.0.1 on ports picked at runtime; every process started here is ended by its
pid in a ``finally``. Run as a script it is a small fleet of vehicles in one process (the load test
spreads 8 vehicles over two of them)::

    python tests/link_helpers.py fleet --connect tcp/127.0.0.1:PORT --names a,b,c,d --duration 25
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from eagle_tuner.link.config import LinkConfig, free_loopback_endpoint
from eagle_tuner.protocol.messages import telemetry_bytes

REPO = Path(__file__).resolve().parent.parent

__all__ = [
    "free_loopback_endpoint",
    "gainset",
    "vehicle_node",
    "tuner",
    "Proc",
    "spawn",
    "spawn_cli",
    "raw_session",
    "REPO",
    "wait_subscribed",
    "wait_repliers",
    "wait_queryable",
]


@functools.cache
def _design(preset: str):
    from eagle_tuner.core import presets

    p = presets.load(preset)
    return p, p.design()


def gainset(preset: str = "eagle-2018", **kw) -> dict:
    """A fresh GainSet dict of a shipped preset (``kw`` go to core.gainset.build)."""
    from eagle_tuner.core import gainset as g

    p, d = _design(preset)
    kw.setdefault("preset", p.meta.name)
    return g.build(d, **kw)


def rehash(gs: dict) -> dict:
    """The same set with its id recomputed (so that a deliberately bad number is not an integrity error)."""
    from eagle_tuner.core import gainset as g

    gs = dict(gs)
    gs["id"] = g.gainset_id(gs)
    return gs


@contextlib.contextmanager
def vehicle_node(endpoint: str | None = None, *, name: str = "sim-1", connect: bool = False, **kw):
    """A started in-process simulated VehicleNode listening (or, connect=True, connecting) on endpoint."""
    from eagle_tuner.link.vehicle import VehicleNode

    endpoint = endpoint or free_loopback_endpoint()
    link = kw.pop("link", None) or (
        LinkConfig(connect=(endpoint,)) if connect else LinkConfig(listen=(endpoint,))
    )
    node = VehicleNode.simulated(name, link=link, **kw)
    node.start()
    try:
        yield node
    finally:
        node.close()


@contextlib.contextmanager
def tuner(endpoint: str | None = None, *, listen: bool = False, link: LinkConfig | None = None):
    from eagle_tuner.link.tuner import TunerClient

    if link is None:
        link = LinkConfig(listen=(endpoint,)) if listen else LinkConfig(connect=(endpoint,))
    client = TunerClient(link)
    try:
        yield client
    finally:
        client.close()


@contextlib.contextmanager
def raw_session(*, connect=(), listen=(), extra: dict | None = None):
    """A plain zenoh session configured by hand, as an independent client would (network rule applied)."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps((extra or {}).pop("mode", "peer")))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    for k, v in (extra or {}).items():
        cfg.insert_json5(k, json.dumps(v))
    s = zenoh.open(cfg)
    try:
        yield s
    finally:
        s.close()


class Proc:
    """A subprocess we started, ended by its pid (SIGTERM, then SIGKILL) when the test is done."""

    def __init__(self, args: list[str], env: dict | None = None, **kw):
        # A script started by path (this file's fleet) imports the checkout's package, as `python -m`
        # with cwd=REPO does, also where the package is not installed from this checkout.
        path = os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
        env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=path, **(env or {}))
        self.args = args
        self.p = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            cwd=str(REPO),
            **kw,
        )
        self.lines: list[str] = []

    @property
    def pid(self) -> int:
        return self.p.pid

    def wait_line(self, text: str, timeout: float = 30.0) -> str:
        """Read stdout until a line containing ``text`` (the process prints it once it is up)."""
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(self.p.stdout, selectors.EVENT_READ)
        end = time.monotonic() + timeout
        try:
            while time.monotonic() < end:
                if not sel.select(timeout=max(0.0, end - time.monotonic())):
                    continue
                line = self.p.stdout.readline()
                if not line:
                    break
                self.lines.append(line)
                if text in line:
                    return line
        finally:
            sel.close()
        raise AssertionError(
            f"{text!r} not seen from {self.args[:4]}...; output so far:\n{''.join(self.lines)}"
        )

    def kill(self) -> None:
        """SIGKILL by pid: the abrupt end the offline tests need."""
        if self.p.poll() is None:
            os.kill(self.p.pid, signal.SIGKILL)
        self.p.wait(timeout=10)

    def stop(self, timeout: float = 10.0) -> int:
        if self.p.poll() is None:
            os.kill(self.p.pid, signal.SIGTERM)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.kill(self.p.pid, signal.SIGKILL)
                self.p.wait(timeout=10)
        rest = self.p.stdout.read() if self.p.stdout else ""
        self.lines.append(rest)
        return self.p.returncode

    def output(self) -> str:
        return "".join(self.lines)


@contextlib.contextmanager
def embedded_app(presets_root, *, scene_fps: float, ready_s: float = 60.0, preset: str = "eagle-2018"):
    """The app with its embedded sim-1 on a free loopback port (never 7447: other runs on this
    machine may want it), presets saved under `presets_root`; stopped afterwards."""
    from eagle_tuner.app.server import AppOptions, start_app
    from eagle_tuner.core import presets

    handle = start_app(
        presets.load(preset),
        options=AppOptions(
            port=0,
            connect=(),
            scene_fps=scene_fps,
            sim_listen=free_loopback_endpoint(),
            presets_root=str(presets_root),
        ),
    )
    try:
        assert handle.wait_ready(ready_s) and handle.shared.warm_error is None, handle.shared.warm_error
        yield handle
    finally:
        handle.stop()


@contextlib.contextmanager
def base_protocol_vehicle(session, name: str):
    """`name` as a vehicle of the base protocol on `session`: alive, answering info without a
    signing key, so a tuner believes its unsigned telemetry and flags it (link/identity.py). The
    caller publishes whatever it wants on `eagle/<name>/...`; nothing it sends is checked."""
    from eagle_tuner.protocol.messages import encode, info_message

    info = info_message(
        vehicle=name, fs=238.0, apply_policy="disarmed_only", k_limit=1000.0, kind="hardware", version="fw"
    )
    q = session.declare_queryable(
        f"eagle/{name}/info", lambda query: query.reply(query.key_expr, encode(info))
    )
    token = session.liveliness().declare_token(f"eagle/{name}/alive")
    try:
        yield
    finally:
        token.undeclare()
        q.undeclare()


class Decoy:
    """A TCP listener on 127.0.0.1:``port`` that counts the connections it accepts (and closes them)."""

    def __init__(self, port: int):
        import socket
        import threading

        self.port = port
        self.accepted = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind(("127.0.0.1", port))  # OSError if someone holds it
        self._sock.listen(16)
        self._sock.settimeout(0.1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except OSError:  # the timeout, or the socket closed
                continue
            self.accepted += 1
            conn.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sock.close()


@contextlib.contextmanager
def decoy_on(port: int):
    """A `Decoy` on ``port``, or None when that port is taken (by another run on this machine)."""
    try:
        d = Decoy(port)
    except OSError:
        yield None
        return
    try:
        yield d
    finally:
        d.close()


def fake_telemetry(name: str, gains_id: str, *, seq: int = 10**9, stamp: float | None = None) -> bytes:
    """An unsigned, armed telemetry sample as an impostor would put it under eagle/<name>/telemetry
    (`stamp`: the optional send time, unix s)."""
    extra = {} if stamp is None else {"stamp": stamp}
    return telemetry_bytes(
        vehicle=name,
        seq=seq,
        t=0.0,
        q=(1, 0, 0, 0),
        w=(0, 0, 0),
        n_hat=(0, 0, 0),
        u=(0, 0, 0),
        q_ref=(1, 0, 0, 0),
        gains_id=gains_id,
        armed=True,
        thrust=0.0,
        **extra,
    )


@contextlib.contextmanager
def spawn(args: list[str], *, ready: str | None = None, timeout: float = 30.0, env: dict | None = None):
    proc = Proc(args, env=env)
    try:
        if ready is not None:
            proc.wait_line(ready, timeout)
        yield proc
    finally:
        proc.stop()


def spawn_cli(*args: str, ready: str | None = None, timeout: float = 30.0, env: dict | None = None):
    return spawn([sys.executable, "-m", "eagle_tuner", *args], ready=ready, timeout=timeout, env=env)


def run_cli(*args: str, timeout: float = 60.0, env: dict | None = None) -> subprocess.CompletedProcess:
    """``eagle-tuner ARGS`` in a subprocess; ``env``: variables set for it on top of ours."""
    return subprocess.run(
        [sys.executable, "-m", "eagle_tuner", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=str(REPO),
        stdin=subprocess.DEVNULL,
        env=None if env is None else {**os.environ, **env},
    )


# -- fleet: several simulated vehicles in one process (load test) -----------------------------------


def _fleet(argv: list[str]) -> int:
    import argparse
    import threading

    from eagle_tuner.link.vehicle import VehicleNode

    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--names", required=True)
    ap.add_argument("--duration", type=float, required=True)
    ap.add_argument("--arm", action="store_true")
    a = ap.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    nodes = [
        VehicleNode.simulated(n, link=LinkConfig(connect=(a.connect,)), seed=i)
        for i, n in enumerate(a.names.split(","))
    ]
    try:
        for n in nodes:
            n.start()
            if a.arm:
                n.arm()
        print("fleet up", flush=True)
        stop.wait(a.duration)
    finally:
        for n in nodes:
            n.close()
    report = {
        n.name: {
            "published": n.stats["published"],
            "missed": n.airframe.missed,
            "publish_errors": n.stats["publish_errors"],
        }
        for n in nodes
    }
    print("fleet report " + json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["fleet"]:
        sys.exit(_fleet(sys.argv[2:]))
    sys.exit(f"usage: {sys.argv[0]} fleet --connect EP --names a,b --duration S")


def wait_subscribed(session, key: str, timeout: float = 10.0) -> bool:
    """Whether `session` learns within `timeout` of a subscriber matching `key`; from then on its
    puts on `key` reach it (a put before that can be lost: field notes). Zenoh's matching status of
    a publisher declared for the question, instead of a sleep."""
    pub = session.declare_publisher(key)
    try:
        end = time.monotonic() + timeout
        while not pub.matching_status.matching:
            if time.monotonic() > end:
                return False
            time.sleep(0.005)
        return True
    finally:
        pub.undeclare()


def wait_repliers(session, key: str, n: int, timeout: float = 10.0) -> bool:
    """Whether a get on `key` from `session` is answered by at least `n` distinct sessions within
    `timeout` (asked again until then): from then on `session` reaches all their queryables."""
    import zenoh  # lazy: as in raw_session, the module's other helpers need no zenoh import

    end = time.monotonic() + timeout
    while True:
        replies = session.get(
            key, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE, timeout=1.0
        )
        repliers = {str(r.replier_id) for r in replies if r.ok is not None}
        if len(repliers) >= n:
            return True
        if time.monotonic() > end:
            return False
        time.sleep(0.02)


def wait_queryable(session, key: str, timeout: float = 10.0) -> bool:
    """Whether `session` learns within `timeout` of a queryable matching `key` (a get before that
    returns at once with no reply: field notes). Zenoh's matching status of a querier."""
    querier = session.declare_querier(key)
    try:
        end = time.monotonic() + timeout
        while not querier.matching_status.matching:
            if time.monotonic() > end:
                return False
            time.sleep(0.005)
        return True
    finally:
        querier.undeclare()
