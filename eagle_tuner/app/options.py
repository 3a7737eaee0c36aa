"""How one run of the app is configured: `AppOptions`, the command's flags as one frozen value.

Its own module, below app/server.py, because the panels' context (app/panels/context.py) holds one
too; ``app.server.AppOptions`` is the same class.
"""

from __future__ import annotations

from dataclasses import dataclass

from .frame_cap import CapMode

__all__ = ["AppOptions"]


@dataclass(frozen=True)
class AppOptions:
    host: str = "127.0.0.1"
    port: int = 8080  #: 0 picks a free port (tests)
    #: Zenoh endpoints of vehicles/routers to reach, added to `zenoh_config`'s; None = none with a
    #: config file, else the vehicles this user runs on this machine (link/registry.py)
    connect: tuple[str, ...] | None = None
    sim_vehicle: bool = True  #: start the embedded simulated vehicle
    #: where the embedded vehicle listens; None = a free loopback port, registered for this user's
    #: commands (app/linkhub.py)
    sim_listen: str | None = None
    live_sim: bool = True  #: run a live simulation per tab
    scene_fps: float = 30.0  #: pose updates per second sent to each tab's 3D scene
    #: the browser's 3D frame cap (app/frame_cap.py): "auto" (30 fps on a GPU-less renderer), "off", or fps
    frame_cap: CapMode = "auto"
    presets_root: str | None = None  #: where "save as" writes (default: core.presets.user_root())
    #: where tabs' unsaved tuning is kept across a restart (app/drafts.py); None = in memory only
    drafts_file: str | None = None
    allow_remote: bool = False  #: allow non-loopback Zenoh endpoints in `connect`
    #: a json5 Zenoh config for the tuner's session (lab logins, TLS: docs/lab/tuner.json5)
    zenoh_config: str | None = None
    verbose: bool = False
    #: require the per-launch login token (app/access.py): None = only when `host` is not loopback
    login: bool | None = None
    #: extra page origins the websocket accepts, e.g. ("https://lab-pc:8443",) behind a TLS proxy
    allow_origins: tuple[str, ...] = ()
    #: PEM certificate chain and key: serve https/wss on `port` (docs/app.md, "Security")
    tls_cert: str | None = None
    tls_key: str | None = None
    #: serve the link's live telemetry to Foxglove on this "HOST:PORT" (app/foxglove_feed.py); None = off
    foxglove: str | None = None
