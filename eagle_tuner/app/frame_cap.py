"""How a page schedules its 3D frames against the tuning panel (web_assets/frame_cap.js explains why).

The script caps the 3D view's frame rate (30 fps on a software WebGL renderer by default), applies
GUI updates without waiting for a frame, and holds frames while an edit of a tuning field waits for
its answer. viser has no public call that runs code in a browser; this module uses its
`RunJavascriptMessage`, the message viser itself sends to load plotly's script, through the
client's message queue (app/_viser_private.py, where every viser internal is fenced), and the script uses the viewer state viser exposes for its own browser
tests (`window.__viserMutable`). Both are private to viser 1.1 (pinned in pyproject.toml): if the
message moves, `install` says so in one line and the page runs without the script; if the viewer
state moves, the script keeps the cap and skips the other two rules.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import TYPE_CHECKING, Literal

from ._viser_private import run_javascript
from .assets import read_asset

if TYPE_CHECKING:
    from viser import ClientHandle

__all__ = [
    "CapMode",
    "CAP_CHOICES",
    "install",
    "set_cap",
    "parse_cap",
    "answer_inputs",
    "answer_ack",
    "run_script",
]

CapMode = Literal["auto", "off"] | int
#: What the Fly panel offers: auto caps at 30 fps only on a software (GPU-less) WebGL renderer.
CAP_CHOICES = ("auto", "off", "15", "20", "30", "60")


def parse_cap(text: str) -> CapMode:
    """A dropdown or CLI value as a cap; ValueError naming the value and what is expected."""
    if text == "auto" or text == "off":  # narrowed to the Literal for the type checker
        return "auto" if text == "auto" else "off"
    try:
        fps = int(text)
    except (TypeError, ValueError):
        fps = -1
    if not 1 <= fps <= 240:
        raise ValueError(f"frame cap {text!r}: expected 'auto', 'off' or frames per second in 1..240")
    return fps


def _run(client: ClientHandle, source: str) -> bool:
    return run_javascript(client, source)


def run_script(client: ClientHandle, source: str) -> bool:
    """Run a script in one browser tab (viser's RunJavascriptMessage; False if this viser lacks it)."""
    return _run(client, source)


def install(client: ClientHandle, mode: CapMode = "auto") -> bool:
    """Send the cap script to one browser tab and set its mode (the script is idempotent)."""
    script = read_asset("frame_cap.js").decode("utf-8")
    return _run(client, script + f"\nwindow.__eagleFrameCap.set({json.dumps(mode)});")


def set_cap(client: ClientHandle, mode: CapMode) -> bool:
    return _run(client, f"window.__eagleFrameCap && window.__eagleFrameCap.set({json.dumps(mode)});")


def answer_inputs(
    client: ClientHandle, inputs: Iterable[str], marks: Iterable[str], details: Iterable[str] = ()
) -> bool:
    """Tell the page which controls (`inputs`, viser element ids) the server answers with a new
    design, which elements every answer updates (`marks`) and which its details update once the
    answer is painted (`details`): while the cap is on, an edit of one holds 3D frames until the
    answer and its details are applied (frame_cap.js, "answer before frames")."""
    args = f"{json.dumps(list(inputs))}, {json.dumps(list(marks))}, {json.dumps(list(details))}"
    return _run(client, f"window.__eagleFrameCap && window.__eagleFrameCap.answerInputs({args});")


def answer_ack(client: ClientHandle, uuid: str) -> bool:
    """Tell the page which hidden control numbers the answers to its edits: once a browser frame has
    painted answer N the page sends "painted:N" to it (frame_cap.js, "the answer's paint")."""
    return _run(client, f"window.__eagleFrameCap && window.__eagleFrameCap.answerAck({json.dumps(uuid)});")
