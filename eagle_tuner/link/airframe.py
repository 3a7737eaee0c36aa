"""The airframe behind a vehicle node: an interface a real companion computer implements, and a simulation.

`VehicleNode` (link/vehicle.py) speaks the protocol; an `Airframe` flies. The node only ever
hands the airframe *validated* controllers (`core.gainset.Controller`), so an implementation needs
no protocol knowledge. What an implementation must guarantee:

- `apply(controller)` is atomic at a sample boundary: sample k runs entirely on the old gains or
  entirely on the new ones, and `AirframeSample.gains_id` says which.
- Every sample, u is clamped to +-``controller.u_max`` (per axis) before it reaches the motors: the
  node refuses a u_max beyond the physical limit, the airframe honours the rest. The node also
  checks each sample's u against the active u_max and counts violations (`VehicleNode.stats`).
- `model` (optional) is the airframe's own discrete model (`core.gainset.VehicleModel`), from its
  parameters; pushed sets are judged on it. None: the node uses the model it was configured with.
- `start(on_sample)` calls ``on_sample`` once per control sample, from the airframe's own thread,
  with ``seq`` increasing by one per sample. ``on_sample`` is quick and never raises.
- `arm`, `disarm`, `set_reference` take effect at the next sample; `armed` reads the current state.
- `kick` and `reset` are optional (the default raises `Unsupported`: a real vehicle is not kicked
  over the network).

A hardware airframe typically forwards `apply` to the flight controller over its serial link,
and calls ``on_sample`` from the thread that reads the flight controller's state stream
(`link.serial_airframe.SerialAirframe`). Such an `apply` may refuse: it raises
`core.gainset.Rejected` when the flight controller's own check rejects the set (the node answers
that reject), or `FlightControllerUnreachable` when the flight controller did not answer (the
node answers nothing, so the tuner reports the vehicle unreachable); either way the set flying
before keeps flying. `arm`, `disarm` and `set_reference` may raise `FlightControllerUnreachable` too.
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..core.gainset import Controller, VehicleModel
from ..core.params import Parameters
from ..core.vehicle_loop import LOOP_HZ
from ..sim import SUBSTEPS, LoopStepper
from ..sim.clock import ClockStats, FixedRateClock

__all__ = ["Airframe", "AirframeSample", "FlightControllerUnreachable", "SimulatedAirframe", "Unsupported"]

Kind = Literal["simulated", "hardware", "hardware-in-the-loop"]


class Unsupported(NotImplementedError):
    """This airframe cannot do that (e.g. `kick` on hardware)."""


class FlightControllerUnreachable(ConnectionError):
    """The flight controller behind the airframe did not answer (its serial line is down)."""


@dataclass(frozen=True)
class AirframeSample:
    """One control sample as the node publishes it (vectors are tuples of floats, q in (w, x, y, z)).

    Each field is a telemetry field of the protocol's table (`protocol.messages.TELEMETRY_FIELDS`,
    same name and meaning), and the node forwards each by its name: an airframe that measures an
    extension field of the table adds it here (default None) and it is published."""

    seq: int
    t: float  #: the vehicle's clock, s
    q: tuple
    w: tuple
    n_hat: tuple
    u: tuple
    q_ref: tuple
    gains_id: str
    armed: bool
    thrust: float
    saturated: bool = False
    missed: int = 0


class Airframe(abc.ABC):
    """What a vehicle node drives (module doc). ``kind`` is reported in VehicleInfo."""

    kind: Kind = "hardware"

    @property
    @abc.abstractmethod
    def fs(self) -> float:
        """The control loop's rate (Hz); GainSets must be discretised at it."""

    @property
    @abc.abstractmethod
    def armed(self) -> bool: ...

    @abc.abstractmethod
    def start(self, on_sample: Callable[[AirframeSample], None]) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...

    @abc.abstractmethod
    def apply(self, controller: Controller) -> None:
        """Run ``controller`` from the next sample boundary on (atomically)."""

    @abc.abstractmethod
    def arm(self) -> None: ...

    @abc.abstractmethod
    def disarm(self) -> None: ...

    @abc.abstractmethod
    def set_reference(self, q_ref: Sequence[float]) -> None:
        """Attitude reference (w, x, y, z), unit, already checked by the node."""

    @property
    def q_ref(self) -> tuple:
        return (1.0, 0.0, 0.0, 0.0)

    @property
    def missed(self) -> int:
        """Control deadlines missed so far (0 if the airframe does not know)."""
        return 0

    @property
    def model(self) -> VehicleModel | None:
        """The airframe's own model from its parameters, or None (module doc)."""
        return None

    def kick(self, torque: Sequence[float], duration: float) -> None:
        """Add a body torque (3,) N m for ``duration`` s (optional: the default raises `Unsupported`)."""
        raise Unsupported(f"a {self.kind} airframe cannot be kicked")

    def reset(self) -> None:
        raise Unsupported(f"a {self.kind} airframe cannot be reset")


def _t(a: Iterable[float]) -> tuple[float, ...]:
    return tuple(float(x) for x in a)


class SimulatedAirframe(Airframe):
    """The nonlinear model (sim.LoopStepper: RK4 on (2.8a), (2.9), (2.6a), sensor noise, the pushed
    observer and controller, saturation) run in real time by one thread at ``fs``.

    Disarmed, the motors are off and the vehicle sits upright on the ground (telemetry keeps flowing
    with u = 0, thrust = 0); arming restarts the plant upright at rest and closes the loop.

    ``saturation``: ``both`` (default: the set's u_max, then each motor's throttle range, as a real
    flight controller does) or ``u_max``. Modes that skip u_max are refused: the protocol promises
    that a vehicle applies u_max every sample.
    """

    kind: Kind = "simulated"

    def __init__(
        self,
        params: Parameters,
        *,
        fs: float = LOOP_HZ,
        seed: int = 0,
        noise: bool = True,
        substeps: int = SUBSTEPS,
        saturation: Literal["both", "u_max"] = "both",
    ) -> None:
        if saturation not in ("both", "u_max"):
            raise ValueError(
                f"saturation = {saturation!r}: expected 'both' or 'u_max' (u_max is always applied)"
            )
        self._params = params
        self._fs = float(fs)
        self._seed, self._noise, self._substeps, self._saturation = seed, noise, substeps, saturation
        self._lock = threading.Lock()
        self._pending: Controller | None = None
        self._pending_posted = False  # the pending controller was already posted to the stepper
        self._controller: Controller | None = None
        self._armed = False
        self._arm_changed = False
        self._q_ref: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
        self._kick: tuple | None = None
        self._reset = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._clock = FixedRateClock(self._fs)
        self._stepper: LoopStepper | None = None  # built by start()
        self.errors = 0

    # -- interface ---------------------------------------------------------------------------------
    @property
    def fs(self) -> float:
        return self._fs

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def q_ref(self) -> tuple:
        return self._q_ref

    @property
    def missed(self) -> int:
        return self._clock.missed

    @property
    def model(self) -> VehicleModel:
        return VehicleModel.from_params(self._params, self._fs, source="simulated airframe parameters")

    @property
    def clock(self) -> ClockStats:
        return self._clock.stats

    @property
    def running(self) -> Controller | None:
        """The controller the loop's stepper flies now (None before start): read inside the
        on_sample callback (the loop's thread) it is the one that produced that sample."""
        stepper = self._stepper
        return stepper.controller if stepper is not None else None

    def apply(self, controller: Controller) -> None:
        # Packed for the kernel here, on the caller's thread (the node's query handler), and only
        # posted to the stepper: the loop's thread takes it at the next sample without that work.
        st = self._stepper
        if st is not None:
            st.set_controller(controller)
        with self._lock:
            if self._controller is None:
                self._controller = controller
            else:
                self._pending = controller
                self._pending_posted = st is not None

    def arm(self) -> None:
        with self._lock:
            if not self._armed:
                self._armed = True
                self._arm_changed = True

    def disarm(self) -> None:
        with self._lock:
            self._armed = False

    def set_reference(self, q_ref: Sequence[float]) -> None:
        with self._lock:
            self._q_ref = _t(q_ref)

    def kick(self, torque: Sequence[float], duration: float) -> None:
        with self._lock:
            self._kick = (_t(torque), float(duration))

    def reset(self) -> None:
        with self._lock:
            self._reset = True

    def start(self, on_sample: Callable[[AirframeSample], None]) -> None:
        if self._controller is None:
            raise RuntimeError("apply() a controller before start()")
        if self._thread is not None:
            raise RuntimeError("the simulated airframe is already running")
        stepper = LoopStepper(
            self._params,
            self._controller,
            substeps=self._substeps,
            noise=self._noise,
            saturation=self._saturation,
            seed=self._seed,
        )
        stepper.step()  # load/compile the kernel before the clock starts
        stepper.reset()
        self._stepper = stepper
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, args=(on_sample,), name="eagle-sim-airframe", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None

    # -- the loop ----------------------------------------------------------------------------------
    def _run(self, on_sample: Callable[[AirframeSample], None]) -> None:
        st = self._stepper
        assert st is not None, "start() builds the stepper before it starts this thread"
        seq = 0
        Ts = 1.0 / self._fs
        zero3 = (0.0, 0.0, 0.0)
        ground_q = (1.0, 0.0, 0.0, 0.0)
        while self._clock.wait(self._stop):
            try:
                with self._lock:  # take everything posted since the last sample, at the boundary
                    if self._pending is not None:
                        if not self._pending_posted:  # applied before start()
                            st.set_controller(self._pending)
                        self._controller, self._pending = self._pending, None
                    ctrl = self._controller
                    assert ctrl is not None, "start() refuses to run without a controller"
                    gains_id = ctrl.id
                    armed, q_ref = self._armed, self._q_ref
                    if self._arm_changed or self._reset:
                        st.reset()
                        self._arm_changed = self._reset = False
                    kick, self._kick = self._kick, None
                if armed:
                    if kick is not None:
                        st.kick(kick[0], kick[1])
                    s = st.step(np.array(q_ref))
                    sample = AirframeSample(
                        seq=seq,
                        t=seq * Ts,
                        q=_t(s.q),
                        w=_t(s.omega),
                        n_hat=_t(s.n_hat),
                        u=_t(s.u),
                        q_ref=q_ref,
                        gains_id=st.controller.id,  # the one that ran this sample (apply posts early)
                        armed=True,
                        thrust=s.thrust,
                        saturated=s.saturated,
                        missed=self._clock.missed,
                    )
                else:
                    sample = AirframeSample(
                        seq=seq,
                        t=seq * Ts,
                        q=ground_q,
                        w=zero3,
                        n_hat=zero3,
                        u=zero3,
                        q_ref=q_ref,
                        gains_id=gains_id,
                        armed=False,
                        thrust=0.0,
                        missed=self._clock.missed,
                    )
                on_sample(sample)
            except Exception:  # the loop never dies of one bad sample; count it instead
                self.errors += 1
            seq += 1
