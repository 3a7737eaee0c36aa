"""Where this user's own sessions listen on this machine: the default of every command given no
``--connect``, ``--listen`` or ``--zenoh-config``.

A fixed port for everybody (tcp/127.0.0.1:7447 was it) links whoever runs on one machine: two
users' apps met there, each one's pushes reached the other's vehicle, and two ``sim-1`` left both
pages blind (``conflict``). Instead each session that accepts connections takes a free 127.0.0.1
port and writes one small file into this user's own folder, and the other commands of the same
user read it:

- a vehicle (``eagle-tuner vehicle``, the app's embedded ``sim-1``) writes a ``vehicle`` entry;
  ``push``, ``vehicles``, ``telemetry`` and the app connect to every live ``vehicle`` entry;
- the app's tuner session writes a ``tuner`` entry; a vehicle started later without link options
  connects to every live ``tuner`` entry, so the running page sees it come up.

The folder (`run_dir`): ``$EAGLE_TUNER_RUN`` if set, else ``$XDG_RUNTIME_DIR/eagle_tuner`` (the
per-user runtime folder, mode 0700, emptied at logout), else ``$XDG_DATA_HOME/eagle_tuner/run``
(default ``~/.local/share/eagle_tuner/run``). It is created 0700 and each entry 0600, so another
user neither reads nor plants one. An entry, ``<role>-<pid>-<n>.json``::

    {"schema": "eagle.endpoint/1", "role": "vehicle", "endpoint": "tcp/127.0.0.1:40123",
     "name": "sim-1", "pid": 4242, "started": 1766400000.0}

Liveness without trusting pids (a pid is reused): the writer keeps an exclusive ``flock`` on its
entry for as long as it runs; the kernel drops the lock when the process ends, however it ends
(``kill -9`` too). A reader that can take the lock knows the writer is gone and removes the file.
An entry that is not well formed, names another schema, or an endpoint off this machine is skipped.
Where ``fcntl`` does not exist (Windows) every entry counts as live and the writer removes its own.

A router stays where the lab's config puts it (``eagle-tuner router`` still defaults to 7447, and
``lab init`` writes it into every client's file); a config file's endpoints are used as written
(link/config.py), never mixed with these.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from .config import LinkConfigError, check_endpoint

try:  # POSIX only; module doc for the fallback
    import fcntl
except ImportError:  # pragma: no cover - not on the Linux machines this runs on
    fcntl = None  # type: ignore[assignment]  # no flock off POSIX: the fallback of the module doc

__all__ = ["Role", "Entry", "Registration", "run_dir", "register", "entries", "endpoints", "SCHEMA"]

SCHEMA = "eagle.endpoint/1"
Role = Literal["vehicle", "tuner"]
_ROLES = ("vehicle", "tuner")
_MAX_ENTRIES = 256  #: entries read at most (a folder filled by mistake cannot stall a command)
_MAX_BYTES = 4096  #: an entry is ~150 bytes
_counter = itertools.count()
_lock = threading.Lock()


def run_dir() -> Path:
    """This user's registry folder (module doc); not created here."""
    env = os.environ.get("EAGLE_TUNER_RUN")
    if env:
        return Path(env)
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime):
        return Path(runtime) / "eagle_tuner"
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "eagle_tuner" / "run"


@dataclass(frozen=True)
class Entry:
    """One live session of this user that accepts connections."""

    role: Role
    endpoint: str
    name: str  #: the vehicle's name ("" for a tuner)
    pid: int
    started: float  #: unix s
    path: Path


class Registration:
    """An entry this process wrote; `close()` (or process exit) withdraws it."""

    def __init__(self, path: Path, fd: int, entry: Entry):
        self.path = path
        self._fd: int | None = fd
        self.entry = entry

    def close(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        with contextlib.suppress(OSError):
            os.close(fd)  # releases the lock

    def __enter__(self) -> Registration:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def register(role: Role, endpoint: str, *, name: str = "") -> Registration:
    """Write this process's entry for a session listening on ``endpoint`` (a 127.0.0.1 endpoint).

    Raises OSError when the folder cannot be written (the caller says so and runs on: the other
    commands then need ``--connect``)."""
    if role not in _ROLES:
        raise ValueError(f"role = {role!r}: expected one of {', '.join(_ROLES)}")
    check_endpoint(endpoint, field="endpoint")
    d = run_dir()
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    with _lock:
        n = next(_counter)
    pid = os.getpid()
    entry = Entry(role, endpoint, name, pid, time.time(), d / f"{role}-{pid}-{n}.json")
    data = json.dumps(
        {
            "schema": SCHEMA,
            "role": role,
            "endpoint": endpoint,
            "name": name,
            "pid": pid,
            "started": entry.started,
        }
    ).encode()
    tmp = d / f".{role}-{pid}-{n}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)  # held until close: the entry's proof of life
        os.write(fd, data)
        os.replace(tmp, entry.path)  # readers never see a half-written entry
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return Registration(entry.path, fd, entry)


def _alive(path: Path) -> bool | None:
    """True while the writer holds its lock, False once it is gone, None if unreadable."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        if fcntl is None:
            return True
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        except OSError:
            return None
        return False
    finally:
        os.close(fd)


def _parse(path: Path) -> Entry | None:
    try:
        if path.stat().st_size > _MAX_BYTES:
            return None
        obj = json.loads(path.read_bytes())
        role, ep, name, pid, started = (
            obj["role"],
            obj["endpoint"],
            obj.get("name", ""),
            obj["pid"],
            obj["started"],
        )
        if obj.get("schema") != SCHEMA or role not in _ROLES or not isinstance(name, str):
            return None
        check_endpoint(ep, field="endpoint")  # loopback only: a file never takes us off this machine
        if isinstance(pid, bool) or not isinstance(pid, int) or not isinstance(started, (int, float)):
            return None
    except (OSError, ValueError, KeyError, TypeError, LinkConfigError):
        return None
    return Entry(role, ep, name, pid, float(started), path)


def entries(role: Role | None = None) -> list[Entry]:
    """The live entries (of ``role``), oldest first; entries of ended processes are removed."""
    d = run_dir()
    try:
        paths = sorted(p for p in d.iterdir() if p.suffix == ".json" and not p.name.startswith("."))
    except OSError:
        return []
    out = []
    for path in paths[:_MAX_ENTRIES]:
        alive = _alive(path)
        if alive is False:
            with contextlib.suppress(OSError):
                path.unlink()
            continue
        e = _parse(path) if alive else None
        if e is not None and (role is None or e.role == role):
            out.append(e)
    out.sort(key=lambda e: e.started)
    return out


def endpoints(role: Role) -> tuple[str, ...]:
    """The endpoints of the live entries of ``role``, each once, oldest first."""
    return tuple(dict.fromkeys(e.endpoint for e in entries(role)))
