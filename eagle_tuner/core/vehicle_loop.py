"""What the vehicle's loop does with a command, and the Tune step: the defaults every tool flies.

Every tool that flies a step (the Tune preview and its verdict in the push dialog, auto-tune,
`eagle-tuner simulate`, the Vehicle tab's step prediction, the review's what-if) takes its input
limits and its observer from the named scenarios of `sim.named`, which take them from here, so a
number one tool prints is the number the next one prints for the same design:

- `VEHICLE_SATURATION` = "both": the vehicle clamps each axis of u to +-u_max of the set every
  sample (docs/protocol.md, "u_max every sample"), then each motor's throttle to [0, 1] (the
  hardware; the simulated airframe of link/airframe.py does the same);
- `VEHICLE_OBSERVER` = True: the vehicle flies on its Kalman estimate, in the set's form;
- `TUNE_STEP_DEG`, `TUNE_DURATION_S`: the Tune page's step (roll, pitch, yaw together).

Plain data in core rather than in sim: the page's first answer (the linear preview of
app/preview.py, the Tune charts' time axis) reads them before the simulator (numba) has loaded.
"""

from __future__ import annotations

from typing import Final

__all__ = [
    "VEHICLE_SATURATION",
    "VEHICLE_OBSERVER",
    "TUNE_STEP_DEG",
    "TUNE_DURATION_S",
    "SATURATION_TEXT",
    "describe_limits",
]

VEHICLE_SATURATION: Final = "both"  #: u_max per axis, then the motors' throttle range (module doc)
VEHICLE_OBSERVER: Final = True  #: the loop runs on the observer's estimate, not on the true state
TUNE_STEP_DEG = (10.0, 10.0, 10.0)  #: roll, pitch, yaw steps of the Tune scenario (deg)
TUNE_DURATION_S = 1.5  #: simulated seconds of the Tune scenario

#: Each saturation mode of the simulator in words (the scenario lines of every table say it).
SATURATION_TEXT = {
    "both": "limits u_max then motors (the vehicle's)",
    "u_max": "limits u_max only",
    "physical": "limits motors only (throttle in [0, 1])",
    "none": "no input limits",
}


def describe_limits(mode: str) -> str:
    """The words for a saturation mode, as the scenario line of a table says them.

    Parameters
    ----------
    mode : {"both", "u_max", "physical", "none"}
        The simulator's saturation mode (docs/simulator.md, step 4).

    Returns
    -------
    str
        E.g. "limits u_max then motors (the vehicle's)".

    Raises
    ------
    KeyError
        If `mode` is not one of SATURATION_TEXT's.
    """
    return SATURATION_TEXT[mode]
