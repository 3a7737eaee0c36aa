"""Hardware in the loop, on this machine: the C flight controller (eagle_tuner/firmware, the host
build) flies the project's simulated airframe, and a `SerialAirframe` on its pseudo-terminal puts
it on Zenoh with the same `VehicleNode` every vehicle uses (docs/firmware.md, "Hardware in the loop").

    simulator (HilPlant, 238 Hz real time)  <-- SOCK_SEQPACKET -->  eagle-fc-host  <-- pty -->
    HilAirframe (SerialAirframe)  -->  VehicleNode  -->  Zenoh

The simulator is the clock, as an IMU is on a board: every sample it sends the sensors (the true
attitude and rates of the nonlinear model plus Gaussian noise, as the simulated vehicle measures
them), waits up to 3/4 of a period for the controller's motor command of that sample, and
integrates the plant over the sample with it (sim/kernel.py's RK4, the same as every simulation
here). A command that comes too late counts as missed and the previous one is held. Disarmed, the
airframe sits upright on the ground; arming restarts it upright at rest.
"""

from __future__ import annotations

import logging
import os
import selectors
import signal
import socket
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..core import gainset as gs_mod
from ..core import presets
from ..core.design import ObserverSpec
from ..core.params import Parameters
from ..core.vehicle_loop import LOOP_HZ
from ..firmware import FirmwareConfig, host_program
from ..sim import SUBSTEPS, kernel
from ..sim.clock import FixedRateClock
from ..sim.plant import CTRL_SIZE, pack_plant
from .config import LinkConfig
from .serial_airframe import SerialAirframe, SerialLine
from .vehicle import VehicleNode

if TYPE_CHECKING:
    import numpy.typing as npt

__all__ = ["HilPlant", "HilAirframe", "HilVehicle", "HilError"]

log = logging.getLogger(__name__)

_SENSOR = struct.Struct("<4sI4d3d")  # board_host.h: "EGS1", k, q (w, x, y, z), gyro rad/s
_MOTOR = struct.Struct("<4sIBBH3d4d")  # "EGM1", k, armed, saturated bits, 0, u (3), throttle (4)


class HilError(RuntimeError):
    """The hardware-in-the-loop setup could not start (compiler, flight controller, port)."""


class HilPlant:
    """The simulated airframe at the other end of the flight controller's sensor socket (module doc).

    ``sensor_var`` (6,): variances of the measured (q1, q2, q3) and gyro rates (rad/s)^2, default
    `ObserverSpec().sensor` (what the simulated vehicle uses); ``noise=False`` measures the truth.
    """

    def __init__(
        self,
        params: Parameters,
        sock: socket.socket,
        *,
        fs: float = LOOP_HZ,
        seed: int = 0,
        noise: bool = True,
        substeps: int = SUBSTEPS,
        sensor_var: npt.ArrayLike | None = None,
        omega_limit: float = 200.0,
    ) -> None:
        self.fs = float(fs)
        self.Ts = 1.0 / self.fs
        self._sock = sock
        self._pc = pack_plant(params)
        self._ctrl = np.zeros(CTRL_SIZE)  # K = 0, full-state: the kernel's input is its noise row (below)
        self._substeps = int(substeps)
        self._ic = kernel.integration_constants(self._pc, self.Ts, self._substeps)
        self._wlim = float(omega_limit)
        var = np.asarray(ObserverSpec().sensor if sensor_var is None else sensor_var, dtype=float)
        self._std = np.sqrt(var) if noise else np.zeros(6)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.clock = FixedRateClock(self.fs)
        self._x = np.zeros(10)
        self._x[0] = 1.0
        self._xh, self._up = np.zeros(9), np.zeros(3)
        self._qref = np.array([[1.0, 0.0, 0.0, 0.0]])
        self._noise, self._tq = np.zeros((1, 9)), np.zeros((1, 3))
        self._rec = np.zeros(13)
        self._kick = np.zeros(3)
        self._kick_left = 0
        self._reset = False
        self.samples = 0  #: samples simulated
        self.late = 0  #: samples whose motor command did not come within 3/4 of a period
        self.crashes = 0  #: times the airframe left the flyable region (|w| beyond the limit)
        self.errors = 0  #: samples that raised (logged; the loop goes on)
        self.armed = False  #: what the last motor command said

    @property
    def truth(self) -> np.ndarray:
        """The plant's state (q0..q3, w rad/s, n rev/s) at the start of the current sample (a copy)."""
        with self._lock:
            return self._x.copy()

    def kick(self, torque: npt.ArrayLike, duration: float) -> None:
        """Add a body torque (3,) N m for ``duration`` s (whole samples) from the next sample."""
        tq = np.asarray(torque, dtype=float).reshape(-1)
        if tq.shape != (3,) or not np.all(np.isfinite(tq)) or not 0 < float(duration) <= 60:
            raise ValueError(f"kick = {torque!r}, {duration!r}: expected 3 finite N m and (0, 60] s")
        with self._lock:
            self._kick = tq
            self._kick_left = max(1, int(np.ceil(float(duration) * self.fs - 1e-9)))

    def reset(self) -> None:
        """Back upright at rest at the next sample."""
        with self._lock:
            self._reset = True

    def start(self) -> None:
        """Load (or compile) the integrator, then run the clock on its own thread."""
        saved = self._x.copy()
        self._integrate(np.zeros(3))
        self._x[:] = saved
        self._thread = threading.Thread(target=self._run, name="eagle-hil-plant", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def _ground(self) -> None:
        self._x[:] = 0.0
        self._x[0] = 1.0

    def _answer(self, k: int, sel: selectors.BaseSelector, wait: float) -> tuple[bool, np.ndarray] | None:
        """The motor command of sample k, or None if it did not come within ``wait`` s."""
        end = time.monotonic() + wait
        while True:
            left = end - time.monotonic()
            if left <= 0 or not sel.select(left):
                return None
            try:
                data = self._sock.recv(256)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:  # the controller's end is gone: no airframe without its controller
                self._stop.set()
                return None
            if not data:
                self._stop.set()
                return None
            if len(data) != _MOTOR.size:
                continue
            magic, kk, armed, _sat, _, *rest = _MOTOR.unpack(data)
            if magic == b"EGM1" and kk == (k & 0xFFFFFFFF):
                return bool(armed), np.array(rest[:3])

    def _run(self) -> None:
        sock = self._sock
        sock.setblocking(False)
        sel = selectors.DefaultSelector()
        sel.register(sock, selectors.EVENT_READ)
        u = np.zeros(3)
        armed = False
        k = 0
        try:
            while self.clock.wait(self._stop):
                try:
                    armed, u, k = self._sample(sock, sel, armed, u, k)
                except Exception:  # the loop never dies of one bad sample; count it instead
                    self.errors += 1
                    log.exception("hil plant sample %d", k)
                    k += 1
        finally:
            sel.close()

    def _sample(
        self, sock: socket.socket, sel: selectors.BaseSelector, armed: bool, u: np.ndarray, k: int
    ) -> tuple[bool, np.ndarray, int]:
        """One sample: measure, send, wait for the command of this sample, integrate."""
        with self._lock:
            if self._reset or not armed:
                self._ground()
                self._reset = False
            x = self._x
            s = 1.0 if x[0] >= 0.0 else -1.0
            v = self._rng.standard_normal(6) * self._std
            q = (s * x[0], s * x[1] + v[0], s * x[2] + v[1], s * x[3] + v[2])
            gyro = x[4:7] + v[3:6]
        try:
            sock.send(_SENSOR.pack(b"EGS1", k & 0xFFFFFFFF, *q, *gyro))
        except (BlockingIOError, InterruptedError):
            pass  # the controller is behind: this sample's command will be late
        except OSError:
            self._stop.set()
            return armed, u, k
        got = self._answer(k, sel, 0.75 * self.Ts)
        if got is None:
            self.late += 1
        else:
            now_armed, u = got
            if now_armed and not armed:
                with self._lock:
                    self._ground()  # arming: upright at rest, motors at hover
            armed = now_armed
        self.armed = armed
        if armed:
            self._integrate(u)
        self.samples += 1
        return armed, u, k + 1

    def _integrate(self, u: np.ndarray) -> None:
        """One sample of the plant under the command u (held): the kernel with K = 0 and full-state
        feedback computes u = 0, so what it applies is exactly its process-noise row, which carries
        the flight controller's command. One integrator for every simulation of the project."""
        with self._lock:
            self._noise[0, 6:9] = u
            if self._kick_left > 0:
                self._tq[0] = self._kick
                self._kick_left -= 1
            else:
                self._tq[0] = 0.0
            before = self._x.copy()
            bad = kernel.sample_step(
                self._x, self._xh, self._up, self._ctrl, self._pc, 0, 0, False, self._substeps, self._ic,
                self._wlim, self._qref, self._noise, self._tq, 0, self._rec,
            )  # fmt: skip
            if bad:  # left the flyable region: it crashed; back on the ground, upright
                self.crashes += 1
                self._x[:] = before
                self._ground()


class HilAirframe(SerialAirframe):
    """A `SerialAirframe` whose airframe is a `HilPlant`: kind ``hardware-in-the-loop``; a kick or
    a reset goes to the simulator (it is the airframe), everything else to the flight controller."""

    # Any: SerialAirframe's keyword options (baud, model, timeouts), each of its own type.
    def __init__(self, port: str | SerialLine, *, plant: HilPlant, **kw: Any) -> None:
        self.plant = plant
        super().__init__(port, kind="hardware-in-the-loop", **kw)

    @property
    def missed(self) -> int:
        """Samples the controller lost plus commands that came too late for the simulator."""
        return super().missed + self.plant.late

    def kick(self, torque: Sequence[float], duration: float) -> None:
        self.plant.kick(torque, duration)

    def reset(self) -> None:
        self.plant.reset()


class HilVehicle:
    """The whole hardware-in-the-loop vehicle in one object (module doc)::

        with HilVehicle("hil-1", link=LinkConfig(listen=("tcp/127.0.0.1:0",))) as hil:
            hil.node ...            # a VehicleNode, kind "hardware-in-the-loop"

    ``line``: given the controller's pty path, returns the path the companion opens (tests put a
    fault-injecting line in between). ``real``: the controller's loop precision.
    """

    def __init__(
        self,
        name: str = "hil-1",
        *,
        preset: str | presets.Preset = "eagle-2018",
        link: LinkConfig | None = None,
        policy: Literal["disarmed_only", "in_flight"] = "disarmed_only",
        k_limit: float = 1000.0,
        decimation: int = 1,
        real: Literal["float", "double"] = "float",
        seed: int = 0,
        noise: bool = True,
        line: Callable[[str], str] | None = None,
        cache: str | os.PathLike | None = None,
        cc: str = "cc",
    ) -> None:
        self.name = name
        self.preset = presets.load(preset) if isinstance(preset, str) else preset
        d = self.preset.design()
        self.initial = gs_mod.build(d, preset=self.preset.meta.name, author=f"vehicle {name}")
        self.config = FirmwareConfig.from_params(
            self.preset.params, self.initial, k_limit=k_limit, policy=policy
        )
        self.fs = d.fs
        self._link, self._policy, self._k_limit, self._decimation = link, policy, k_limit, decimation
        self._seed, self._noise, self._line = seed, noise, line
        try:
            self.program = host_program(self.config, real=real, cache=cache, cc=cc)
        except Exception as e:
            raise HilError(f"cannot build the flight controller: {e}") from None
        self.proc: subprocess.Popen | None = None
        self.plant: HilPlant | None = None
        self.airframe: HilAirframe | None = None
        self.node: VehicleNode | None = None
        self.pty = ""
        self.fc_lines: list[str] = []  #: what the controller process printed
        self._drainer: threading.Thread | None = None  # reads the process output after start-up
        self._sock: socket.socket | None = None

    def start(self) -> HilVehicle:
        """`prepare` and start the node (returns once it is on the link)."""
        node = self.prepare()
        try:
            node.start()
        except BaseException:
            self.close()
            raise
        return self

    def prepare(self) -> VehicleNode:
        """Start the controller process, the simulator and the bridge; return the node, not yet
        started (`eagle-tuner hil` starts it itself, as `eagle-tuner vehicle` does its own)."""
        pty = self.start_controller()
        try:
            port = self._line(pty) if self._line is not None else pty
            model = gs_mod.VehicleModel.from_params(
                self.preset.params, self.fs, source="hil airframe parameters"
            )
            assert self.plant is not None, "start_controller() started it"
            self.airframe = HilAirframe(port, plant=self.plant, model=model)
            self.node = VehicleNode(
                self.airframe,
                self.initial,
                name=self.name,
                link=self._link,
                policy=self._policy,
                k_limit=self._k_limit,
                decimation=self._decimation,
            )
        except BaseException:
            self.close()
            raise
        return self.node

    def start_controller(self) -> str:
        """Only the controller process and the simulated airframe it flies: returns the path of
        its serial line (for any companion, e.g. ``eagle-tuner vehicle --serial PATH``)."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._sock = ours
        try:
            self.proc = subprocess.Popen(
                [str(self.program), "--sim-fd", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        finally:
            theirs.close()
        try:
            self.pty = self._wait_pty(10.0)
            self._drainer = threading.Thread(target=self._drain, name="eagle-fc-output", daemon=True)
            self._drainer.start()
            self.plant = HilPlant(self.preset.params, ours, fs=self.fs, seed=self._seed, noise=self._noise)
            self.plant.start()
        except BaseException:
            self.close()
            raise
        return self.pty

    def _wait_pty(self, timeout: float) -> str:
        assert self.proc is not None and self.proc.stdout is not None, "start() opened the process"
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        end = time.monotonic() + timeout
        try:
            while time.monotonic() < end:
                if not sel.select(max(0.0, end - time.monotonic())):
                    continue
                line = self.proc.stdout.readline()
                if not line:
                    break
                self.fc_lines.append(line.rstrip("\n"))
                if line.startswith("eagle-fc: pty "):
                    return line.split()[2]
        finally:
            sel.close()
        raise HilError("the flight controller did not start: " + " | ".join(self.fc_lines[-5:]))

    def _drain(self) -> None:
        proc = self.proc
        if proc is None or proc.stdout is None:
            return
        for line in proc.stdout:
            self.fc_lines.append(line.rstrip("\n"))
            del self.fc_lines[:-200]

    def close(self) -> None:
        """Stop the node, the bridge, the simulator and the controller process (by its pid)."""
        for part in (self.node, self.airframe):
            if part is not None:
                try:
                    part.close()
                except Exception:
                    log.exception("closing %s", type(part).__name__)
        if self.plant is not None:
            self.plant.stop()
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5.0)
        # The controller's last lines ("eagle-fc: stopped (signal)") are read by the drainer after
        # the process exits (its stdout then ends): wait for them, so whoever prints fc_lines after
        # close() sees the whole of them.
        if self._drainer is not None and self._drainer is not threading.current_thread():
            self._drainer.join(timeout=2.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self.node = None

    def __enter__(self) -> HilVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
