"""LoopStepper: the closed loop one control sample at a time, for the live view and the simulated vehicle.

Each `step(q_ref)` runs exactly one sample of the loop of `sim/kernel.py` (measure, estimate,
u[k] = -K (xhat - xref), saturate, observer update, integrate the nonlinear plant over Ts) in one
call of the compiled `kernel.step_packed` (one buffer, 4 arguments), 5-15 us in all. Thread safety:
one lock guards the state; a new controller or parameter set is only *posted* by `set_controller` /
`set_params` and taken at the start of the next `step`, so a swap always happens at a sample
boundary, never mid-sample.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core.design import Design, ObserverSpec
from ..core.gainset import Controller
from ..core.params import Parameters
from ..core.vehicle_loop import VEHICLE_OBSERVER, VEHICLE_SATURATION
from .options import SUBSTEPS
from .plant import SaturationMode, SimError, observer_code, pack_controller, pack_plant, saturation_code
from .runner import initial_state
from .scenario import unit_quaternion

if TYPE_CHECKING:
    import numpy.typing as npt

__all__ = ["LoopStepper", "Sample"]

_NOISE_CHUNK = 512  # samples of noise drawn at once: one numpy call per ~2 s of flight at 238 Hz


@dataclass(frozen=True)
class Sample:
    """One control sample k at time t = k Ts (the state *before* the sample's integration).

    q (4,) wxyz and omega (3,) rad/s: the true plant; n_hat (3,) rps: the estimate the controller
    used; u (3,): the command sent (after saturation); motor_speeds (4,) rps: n_h + MOTOR_MIX @ n;
    thrust: the hover throttle u_h (the collective this attitude loop holds); saturated: any axis
    limited; diverged: the loop left the finite / |omega| <= omega_limit region (state held).
    """

    k: int
    t: float
    q: np.ndarray
    omega: np.ndarray
    n_hat: np.ndarray
    u: np.ndarray
    q_ref: np.ndarray
    motor_speeds: np.ndarray
    thrust: float
    saturated: bool
    diverged: bool = False


class LoopStepper:
    """The sampled-data loop stepped by the caller; see the module doc.

    Options (keyword-only): substeps (integration steps per sample, SimOptions), observer (False = full-state feedback on
    the true state), noise (measurement noise at `sensor_var`), process_noise (on the input, at
    `process_var`), saturation (default the vehicle's, core.vehicle_loop: u_max then the motors), delay (one-sample computation delay), seed, omega_limit (rad/s).
    controller: a core.gainset.Controller, or a Design (whose ObserverSpec then gives the default
    variances; otherwise they default to core.design.ObserverSpec()'s). set_controller also takes either.
    """

    def __init__(
        self,
        params: Parameters,
        controller: Controller | Design,
        *,
        substeps: int = SUBSTEPS,
        observer: bool = VEHICLE_OBSERVER,
        noise: bool = True,
        process_noise: bool = False,
        saturation: SaturationMode = VEHICLE_SATURATION,
        delay: bool = False,
        seed: int = 0,
        sensor_var: npt.ArrayLike | None = None,
        process_var: npt.ArrayLike | None = None,
        omega_limit: float = 200.0,
        q0: npt.ArrayLike | None = None,
    ) -> None:
        if (
            isinstance(substeps, bool)
            or not isinstance(substeps, (int, np.integer))
            or not 1 <= substeps <= 1000
        ):
            raise SimError("substeps", substeps, "an integer in [1, 1000]")
        self._sat = saturation_code(saturation)
        self.saturation = saturation
        self._observer_on = bool(observer)
        self._substeps = int(substeps)
        self._delay = bool(delay)
        if not (isinstance(omega_limit, (int, float)) and omega_limit > 0):
            raise SimError("omega_limit", omega_limit, "a positive number of rad/s")
        self._wlim = float(omega_limit)
        # A Design brings its own variances (its ObserverSpec); a bare Controller carries none.
        spec = controller.observer_spec if isinstance(controller, Design) else ObserverSpec()
        if isinstance(controller, Design):
            controller = controller.controller()
        sv = np.asarray(spec.sensor if sensor_var is None else sensor_var, dtype=float)
        pv = np.asarray(spec.process if process_var is None else process_var, dtype=float)
        if sv.shape != (6,) or not np.all(np.isfinite(sv)) or np.any(sv < 0):
            raise SimError("sensor_var", sensor_var, "6 variances >= 0 (q1 q2 q3 wx wy wz)")
        if pv.shape != (3,) or not np.all(np.isfinite(pv)) or np.any(pv < 0):
            raise SimError("process_var", process_var, "3 variances >= 0 (ux uy uz)")
        self._std = np.concatenate(
            [np.sqrt(sv) if noise else np.zeros(6), np.sqrt(pv) if process_noise else np.zeros(3)]
        )
        self._noisy = bool(np.any(self._std > 0))
        self._rng = np.random.default_rng(seed)
        self._noise = np.zeros((_NOISE_CHUNK, 9))
        self._ni = _NOISE_CHUNK
        self._lock = threading.Lock()
        # Posted by set_controller / set_params, taken under the lock at the next sample boundary.
        self._pending_ctrl: tuple[np.ndarray, int, Controller] | None = None
        self._pending_params: tuple[np.ndarray, Parameters] | None = None
        self._install_controller(controller)
        self._install_params(params)
        # Everything the kernel touches lives in one buffer (kernel.step_packed); these are views.
        from . import kernel as K  # lazy: numba's import (~0.5 s) stays out of `import eagle_tuner.sim`

        self._step_packed = K.step_packed
        self._st = np.zeros(K.ST_SIZE)
        self._x = self._st[K.ST_X : K.ST_XH]
        self._xh = self._st[K.ST_XH : K.ST_UP]
        self._up = self._st[K.ST_UP : K.ST_QREF]
        self._qref = self._st[K.ST_QREF : K.ST_NOISE]
        self._noise_row = self._st[K.ST_NOISE : K.ST_TQ]
        self._tq = self._st[K.ST_TQ : K.ST_REC]
        self._rec = self._st[K.ST_REC : K.ST_SIZE]
        self._cfg = np.array([self._obs, self._sat, float(self._delay), self._substeps, self.Ts, self._wlim])
        self._kick_tq = np.zeros(3)
        self._kick_left = 0
        self.reset(q0)

    # -- configuration, posted and taken at the next sample boundary ---------------------------------
    def _packed_controller(self, c: Controller | Design) -> tuple[np.ndarray, int, float]:
        if isinstance(c, Design):
            c = c.controller()
        ctrl = pack_controller(c)
        obs = observer_code(self._observer_on, getattr(c, "observer", None))
        fs = getattr(c, "fs", None)
        if not isinstance(fs, (int, float)) or not math.isfinite(fs) or fs <= 0:
            raise SimError("controller.fs", fs, "a positive sample rate in Hz")
        return ctrl, obs, float(fs)

    def _install_controller(self, c: Controller | Design) -> None:
        self._ctrl, self._obs, self.fs = self._packed_controller(c)
        c = c.controller() if isinstance(c, Design) else c
        self.Ts = 1.0 / self.fs
        self.controller = c

    def _install_params(self, p: Parameters) -> None:
        self._pc = pack_plant(p)
        self.params = p
        self._mix = self._pc[13:25].reshape(4, 3)

    def set_controller(self, controller: Controller | Design) -> None:
        """Validate now (SimError, nothing changes), swap at the start of the next step.

        Parameters
        ----------
        controller : Controller or Design
            The new gains; its fs (Hz) must equal the loop's.

        Returns
        -------
        None

        Raises
        ------
        SimError
            On a bad controller or a different sample rate; the running controller stays.
        """
        ctrl, obs, fs = self._packed_controller(controller)
        if abs(fs - self.fs) > 1e-9 * self.fs:
            raise SimError("controller.fs", fs, f"the loop's rate {self.fs:g} Hz")
        if isinstance(controller, Design):
            controller = controller.controller()
        with self._lock:
            self._pending_ctrl = (ctrl, obs, controller)

    def set_params(self, params: Parameters) -> None:
        """A new plant (e.g. a changed inertia): validated now, taken at the next sample boundary.

        Parameters
        ----------
        params : Parameters
            The plant to fly from the next sample on (SI units).

        Returns
        -------
        None
        """
        pc = pack_plant(params)
        with self._lock:
            self._pending_params = (pc, params)

    def kick(self, torque_Nm: npt.ArrayLike, duration_s: float) -> None:
        """Add a body torque (3,) N m for duration_s (rounded up to whole samples) from the next step.

        Parameters
        ----------
        torque_Nm : array_like (3,)
            Torque about body x, y, z (N m).
        duration_s : float
            How long it acts (s), in (0, 60].

        Returns
        -------
        None

        Raises
        ------
        SimError
            If the torque is not 3 finite numbers or the duration is out of range.
        """
        tq = np.asarray(torque_Nm, dtype=float).reshape(-1) if np.ndim(torque_Nm) else None
        if tq is None or tq.shape != (3,) or not np.all(np.isfinite(tq)):
            raise SimError("torque_Nm", torque_Nm, "3 finite numbers (N m about body x, y, z)")
        if (
            isinstance(duration_s, bool)
            or not isinstance(duration_s, (int, float))
            or not 0 < duration_s <= 60
        ):
            raise SimError("duration_s", duration_s, "a duration in (0, 60] s")
        with self._lock:
            self._kick_tq = tq.copy()
            self._kick_left = max(1, int(math.ceil(duration_s * self.fs - 1e-9)))

    def reset(self, q0: npt.ArrayLike | None = None, omega0: npt.ArrayLike | None = None) -> None:
        """Restart at attitude q0 ((4,) wxyz or a (3,) vector part; default upright) at rest, t = 0.

        The estimate starts at the true state and the motors at hover.

        Parameters
        ----------
        q0 : array_like (4,) or (3,), optional
            Initial attitude (w, x, y, z), or its vector part; upright if None.
        omega0 : array_like (3,), optional
            Initial body rates (rad/s); zero if None.

        Returns
        -------
        None

        Raises
        ------
        SimError
            If q0 is not a non-zero quaternion or omega0 not 3 finite numbers.
        """
        q = _IDENTITY if q0 is None else unit_quaternion("q0", q0)
        w = np.zeros(3) if omega0 is None else np.asarray(omega0, dtype=float).reshape(-1)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise SimError("omega0", omega0, "3 finite numbers in rad/s")
        # The estimate starts at the true state: a live view should not open with an observer transient.
        x0, xh0 = initial_state(q, w, observer_init="true")
        with self._lock:
            self._x[:] = x0
            self._xh[:] = xh0
            self._up[:] = 0.0
            self._k = 0
            self._kick_left = 0
            self.diverged = False

    # -- the sample ---------------------------------------------------------------------------------
    def _next_noise(self) -> None:
        """Put the next noise row into the kernel's buffer (left at zero when there is no noise)."""
        if not self._noisy:
            return
        if self._ni >= _NOISE_CHUNK:
            self._noise = self._rng.standard_normal((_NOISE_CHUNK, 9)) * self._std
            self._ni = 0
        self._noise_row[:] = self._noise[self._ni]
        self._ni += 1

    def step(self, q_ref: npt.ArrayLike | None = None) -> Sample:
        """Run one control sample towards q_ref ((4,) wxyz; default upright) and return it.

        Parameters
        ----------
        q_ref : array_like (4,), optional
            Reference attitude (w, x, y, z), normalised here; upright if None.

        Returns
        -------
        Sample
            The sample at t = k Ts (s), the state before its integration: attitude, rates (rad/s),
            the estimate's motor speeds (rev/s), the command u (fractions of full throttle), saturation
            and divergence.

        Raises
        ------
        SimError
            If q_ref is not a non-zero quaternion.
        """
        qr = _IDENTITY if q_ref is None else unit_quaternion("q_ref", q_ref)
        with self._lock:
            if self._pending_ctrl is not None:
                self._ctrl, self._obs, self.controller = self._pending_ctrl
                self._cfg[0] = self._obs
                self._pending_ctrl = None
            if self._pending_params is not None:
                self._pc, self.params = self._pending_params
                self._mix = self._pc[13:25].reshape(4, 3)
                self._pending_params = None
            x = self._x
            q, w, n = x[0:4].copy(), x[4:7].copy(), x[7:10].copy()
            k = self._k
            if self.diverged:
                rec = self._rec
            else:
                self._next_noise()
                if self._kick_left > 0:
                    self._tq[:] = self._kick_tq
                    self._kick_left -= 1
                else:
                    self._tq[:] = 0.0
                self._qref[:] = qr
                bad = self._step_packed(self._st, self._ctrl, self._pc, self._cfg)
                rec = self._rec
                if bad:
                    # Hold the last good state (the one returned now): NaN never leaves the stepper;
                    # the estimate is re-initialised by reset(), which is the only way on.
                    x[0:4], x[4:7], x[7:10] = q, w, n
                    self.diverged = True
                self._k = k + 1
            return Sample(
                k=k,
                t=k * self.Ts,
                q=q,
                omega=w,
                n_hat=rec[6:9].copy(),
                u=rec[9:12].copy(),
                q_ref=qr.copy(),
                motor_speeds=self._pc[11] + self._mix @ n,
                thrust=float(self._pc[12]),
                saturated=bool(int(rec[12])),
                diverged=self.diverged,
            )

    @property
    def t(self) -> float:
        """Time of the next sample, s."""
        return self._k * self.Ts


# Kept writable: numba compiles a separate specialisation for read-only arrays. Never handed out.
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
