"""The 3D frame cap of a page (web_assets/frame_cap.js explains why it exists).

viser has no public call that runs code in a browser; this module uses its `RunJavascriptMessage`,
the message viser itself sends to load plotly's script, through the client's message queue. Both
are private to viser 1.1 (pinned in pyproject.toml); if they move, `install` says so in one line
and the page works without a cap.
"""

from __future__ import annotations

import json
from typing import Literal, Union

from .assets import read_asset

__all__ = ["CapMode", "CAP_CHOICES", "install", "set_cap", "parse_cap"]

CapMode = Union[Literal["auto", "off"], int]
#: What the Fly panel offers: auto caps at 30 fps only on a software (GPU-less) WebGL renderer.
CAP_CHOICES = ("auto", "off", "15", "20", "30", "60")


def parse_cap(text: str) -> CapMode:
    """A dropdown or CLI value as a cap; ValueError naming the value and what is expected."""
    if text in ("auto", "off"):
        return text
    try:
        fps = int(text)
    except (TypeError, ValueError):
        fps = -1
    if not 1 <= fps <= 240:
        raise ValueError(f"frame cap {text!r}: expected 'auto', 'off' or frames per second in 1..240")
    return fps


def _run(client, source: str) -> bool:
    try:
        from viser import _messages

        client.gui._websock_interface.queue_message(_messages.RunJavascriptMessage(source=source))
    except (ImportError, AttributeError) as e:  # a viser without these internals: no cap
        print(f"eagle-tuner: 3D frame cap unavailable with this viser ({e})")
        return False
    return True


def install(client, mode: CapMode = "auto") -> bool:
    """Send the cap script to one browser tab and set its mode (the script is idempotent)."""
    script = read_asset("frame_cap.js").decode("utf-8")
    return _run(client, script + f"\nwindow.__eagleFrameCap.set({json.dumps(mode)});")


def set_cap(client, mode: CapMode) -> bool:
    return _run(client, f"window.__eagleFrameCap && window.__eagleFrameCap.set({json.dumps(mode)});")
