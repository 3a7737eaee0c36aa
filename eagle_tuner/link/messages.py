"""Moved to `eagle_tuner.protocol.messages` (issue 13 item 3: one zenoh-free owner of the messages).

A thin re-export, kept ONLY because helpers still running on 2026-12-15 (h2-page, h3-lab,
h5-reviewtab, h7-tune) import ``eagle_tuner.link.messages``; the lead switches those imports to
``eagle_tuner.protocol`` after merging them and then deletes this file. Add nothing here.
"""

from ..protocol.messages import *  # noqa: F403
from ..protocol.messages import (  # noqa: F401 - public constants outside __all__ that callers use
    MAX_KICK_DURATION,
    MAX_KICK_TORQUE,
    MAX_REF_TILT,
    STAMP_RANGE,
    __all__,  # noqa: F401
)
