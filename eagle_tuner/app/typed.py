"""Typed fields that commit on Enter, Tab or clicking away (web_assets/typed_fields.js says why).

`install(client, text_ids, slider_ids)` sends the script to one tab and registers the text fields
whose keystrokes are held until committed, and the sliders whose own number box is hidden (it
clamps to the slider's range without saying so; the typed field beside it is the source of truth).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import TYPE_CHECKING

from . import frame_cap
from .assets import read_asset

if TYPE_CHECKING:
    import viser

__all__ = ["install"]


def install(
    client: viser.ClientHandle,
    text_ids: Iterable[str],
    slider_ids: Iterable[str] = (),
    keep_in_view: Iterable[str] = (),
) -> bool:
    """Also keeps the charts whose titles start with one of `keep_in_view` at the top of the
    panel while the fields under them scroll."""
    script = read_asset("typed_fields.js").decode("utf-8")
    args = f"{json.dumps(list(text_ids))}, {json.dumps(list(slider_ids))}"
    sticky = "".join(f"\nwindow.__eagleTyped.keepInView({json.dumps(t)});" for t in keep_in_view)
    return frame_cap.run_script(client, script + f"\nwindow.__eagleTyped.register({args});" + sticky)
