"""What the Push confirmation shows, and the model prediction of a vehicle's flight (pure functions)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ... import sim
from ...core import gainset as gs_mod
from ...core import quaternion as quat
from ...core.model import STATE_NAMES
from ..render import matrix_html

if TYPE_CHECKING:
    from ...core.params import Parameters
    from ...protocol.messages import Telemetry, VehicleInfo
    from ..model_check import ModelCheck

__all__ = [
    "diff_markdown",
    "checks_markdown",
    "predict",
    "CHECKS",
    "verdict_markdown",
    "stored_verdict",
    "stored_verdict_markdown",
]

#: The vehicle's checks in the protocol's order (docs/protocol.md, "Applying gains").
CHECKS = (
    ("schema", "schema eagle.gains/1 and every field present"),
    ("shape", "Ad 9x9, Bd 9x3, Cd 6x9, K 3x9, L 9x6, u_max 3"),
    ("non_finite", "every number finite"),
    ("integrity", "id = SHA-256 of the content"),
    ("rate", "fs equals the vehicle's loop rate"),
    ("limit", "every |K|, |L| entry within the vehicle's bound"),
    ("model", "Ad, Bd, Cd equal the vehicle's own model (within 1e-6, relative)"),
    ("unstable", "spectral radius of Ad - Bd K < 1, on the vehicle's model"),
    ("observer_unstable", "estimator error dynamics strictly stable, on the vehicle's model"),
    ("armed", "not armed, or policy in_flight and allow_in_flight"),
)


def _rho(gs: dict) -> float:
    Ad, Bd, K = (np.asarray(gs[k], dtype=float) for k in ("Ad", "Bd", "K"))
    return float(np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K))))


def diff_markdown(new: dict, active: dict | None) -> tuple[str, str]:
    """The change a push makes: (markdown: ids, fs, observer, spectral radius, |K|, |L|; HTML: the
    K table, new or its change). K is a narrow HTML table (render.matrix_html, as the Tune tab's):
    as a markdown table its last columns (ny, nz) were cut off at the dialog's right edge."""
    states = STATE_NAMES
    if active is None:
        head = f"The vehicle's active set is **unknown**; pushing `{new['id']}`."
        return head, "<b>K</b> (new)" + matrix_html(np.asarray(new["K"]), ("ux", "uy", "uz"), states)
    if active.get("id") == new["id"]:
        return f"The vehicle already runs `{new['id']}`: pushing it again changes nothing.", ""
    K1, K0 = np.asarray(new["K"], dtype=float), np.asarray(active["K"], dtype=float)
    L1, L0 = np.asarray(new["L"], dtype=float), np.asarray(active["L"], dtype=float)
    rows = [
        ("id", active.get("id"), new["id"]),
        ("preset", active.get("preset"), new.get("preset")),
        ("fs (Hz)", active.get("fs"), new["fs"]),
        ("observer", active.get("observer"), new["observer"]),
        ("spectral radius", f"{_rho(active):.5f}", f"{_rho(new):.5f}"),
        ("max abs K", f"{np.max(np.abs(K0)):.4g}", f"{np.max(np.abs(K1)):.4g}"),
        ("max abs L", f"{np.max(np.abs(L0)):.4g}", f"{np.max(np.abs(L1)):.4g}"),
        ("allow in flight", active.get("allow_in_flight"), new.get("allow_in_flight")),
    ]
    table = "|  | active | new |\n|---|---|---|\n" + "".join(f"|{a}|{b}|{c}|\n" for a, b, c in rows)
    table += f"\nmax abs change of L: {np.max(np.abs(L1 - L0)):.4g}"
    return table, "<b>K new - K active</b>" + matrix_html(K1 - K0, ("ux", "uy", "uz"), states)


def checks_markdown(gs: dict, info: VehicleInfo | None, armed: bool, model: ModelCheck | None = None) -> str:
    """The vehicle's checks and how this set fares against them with what we know of the vehicle.

    ``model`` (app.model_check.ModelCheck): the set's model against the vehicle's announced one;
    the set is validated on the vehicle's model when the tuner can rebuild it, and a model the
    tuner cannot rebuild but knows to differ is reported as the ``model`` refusal it will be."""
    lines = ["**The vehicle will check, in order:**"] + [
        f"{i + 1}. `{c}`: {d}" for i, (c, d) in enumerate(CHECKS)
    ]
    if info is None:
        lines.append("\nThe vehicle did not answer its info query: its rules are unknown.")
        return "\n".join(lines)
    vm = model.model if model is not None else None
    rules = gs_mod.VehicleRules(
        fs=info.fs, k_limit=info.k_limit, policy=info.apply_policy, armed=armed, model=vm
    )
    before_model = {c for c, _ in CHECKS[: [c for c, _ in CHECKS].index("model")]}
    try:
        gs_mod.validate(gs, rules)
        code = None
        verdict = "passes every check"
    except gs_mod.Rejected as r:
        code = r.code
        verdict = f"⚠️ expected **rejected `{r.code}`**: {r.reason}"
    if (
        model is not None
        and model.matches is False
        and model.vehicle is not None  # always so when matches is False
        and vm is None
        and code not in before_model
    ):
        # The vehicle's model differs and its parameters are unknown here: it refuses `model`.
        verdict = (
            f"⚠️ expected **rejected `model`**: the vehicle's model `{model.vehicle.id}` is not "
            f"this set's `{model.set_id}`"
        )
    if model is None or model.vehicle is None:
        how = (
            "the vehicle does not announce its model: checked on the set's own matrices "
            "(it may still refuse `model`)"
        )
    else:
        same = "the same" if model.matches else "**different**"
        how = (
            f"its model `{model.vehicle.id}` ({model.vehicle.source or 'source not given'}), "
            f"this set's `{model.set_id}`: {same}"
        )
    lines.append(
        f"\nVehicle: {info.kind}, fs {info.fs:g} Hz, bound {info.k_limit:g}, policy `{info.apply_policy}`, "
        f"{'armed' if armed else 'disarmed'}; {how}.\n\nChecked here against those rules: {verdict}"
    )
    return "\n".join(lines)


def verdict_markdown(verdict: sim.Verdict | None) -> str | None:
    """The push dialog's line on the design's nonlinear verdict (sim.judge of the Tune preview):
    None when it is fine (nothing to confirm), else a warning the user must acknowledge."""
    if verdict is None:
        return "The nonlinear preview has not run yet (the simulator is warming up): its verdict is unknown."
    if verdict.fine:
        return None
    return (
        f"⚠️ **The vehicle's checks are linear; the nonlinear preview {verdict.headline}.** "
        f"{verdict.detail}. Tick the box to push it anyway."
    )


def stored_verdict(gs: dict, params: Parameters) -> sim.Verdict | None:
    """sim.judge of a stored set (a revert's or a re-push's) flying the Tune step on `params`, in
    the vehicle's loop (`sim.tune_step`, as the tab's own preview); None if the set cannot fly."""
    try:
        c = gs_mod.validate(gs, gs_mod.VehicleRules(fs=float(gs["fs"]), k_limit=float("inf")))
        return sim.tune_step().run(params, c).verdict
    except (gs_mod.Rejected, ValueError, KeyError, TypeError):
        return None


def stored_verdict_markdown(verdict: sim.Verdict | None, warm: bool) -> str:
    """The dialog's line on a stored set's nonlinear verdict (`stored_verdict`, on this tab's
    parameters); `warm`: whether the simulator has loaded (the tab's own preview is nonlinear)."""
    if not warm:
        return "The simulator is still warming up: this set's nonlinear verdict is not known yet."
    if verdict is None:
        return "⚠️ This set cannot be flown in the simulator here: its nonlinear verdict is unknown."
    if verdict.fine:
        return f"The nonlinear preview of this set on this tab's parameters: **{verdict.headline}**."
    return (
        f"⚠️ **The vehicle's checks are linear; the nonlinear preview of this set on this tab's "
        f"parameters {verdict.headline}.** {verdict.detail}. Tick the box to push it anyway."
    )


def predict(
    params: Parameters, active: dict | None, history: list[Telemetry]
) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, attitude deg (n, 3)) of the model flying the vehicle's active gains through the same
    reference history, from the first telemetry sample's attitude and rate, in the vehicle's loop
    (`sim.replay`, noise off); None if not possible."""
    if active is None or len(history) < 2:
        return None
    try:
        c = gs_mod.validate(active, gs_mod.VehicleRules(fs=float(active["fs"]), k_limit=float("inf")))
        first = history[0]
        t = np.array([tm.t for tm in history])
        # The vehicle's loop (u_max, then the motors; its observer), as every named scenario flies it.
        span = max(float(t[-1] - t[0]), 1.0 / c.fs)
        stepper = sim.replay(span, np.asarray(first.q), np.asarray(first.w)).stepper(params, c)
        q = np.empty((len(history), 4))
        for i, tm in enumerate(history):
            q[i] = stepper.step(np.asarray(tm.q_ref)).q
    except (gs_mod.Rejected, ValueError, KeyError, TypeError):
        return None
    return t, np.degrees(quat.to_rpy(q))
