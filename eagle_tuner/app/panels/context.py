"""The one contract every panel is built on: ``Panel(ctx: PanelContext)``.

A panel gets this small, frozen context from its tab instead of the tab itself, so what a panel
may touch is written down here: the tab's viser client parts (gui, scene, notifications,
downloads), the tab's tuning session through `snapshot()` (taken under the session's lock, so a
panel thread never reads half an edit) and `load()`, the shared link hub's operations (`hub()`:
push, command, recording, active gains, feeds; None until the link is up), and a few typed values
the tab's panels share (`TabValues`), which replace looking another panel up by its title.

A panel is a `Panel` (the Protocol below): it subclasses `PanelHooks` and overrides the hooks it
needs; the tab calls every hook on every panel, the defaults do nothing (a hook name a panel
misspells is a test failure, tests/test_app_panel_contract.py, not a hook silently never called):
``on_design(design)`` after every accepted design, ``on_ready(error)`` when warm-up ends,
``on_link_event(kind, name, data)`` (Zenoh's threads: quick, no network calls),
``on_presets_changed()`` when any tab saved a preset, ``on_identity(author, group)`` once per page
load (the browser's remembered author and lab group), ``answer_ids() -> (inputs, marks)`` (the
controls whose edits the page answers at once, app/frame_cap.py), ``close()`` when the tab closes.

Every panel class is its own builder, ``Panel(ctx)`` (panels/__init__.py lists them). The hub's
operations a panel may use are listed in docs/architecture.md ("The panel contract"); the Tune
tab's form (panels/tuning.py) is the one exception, the tab's own view of its session.

Typing viser: a handle's ``value = ...`` carries an ignore of mypy's ``misc`` code: mypy cannot see
viser 1.1.1's setter of ``_GuiInputHandle.value`` (a method sits between the property and its
setter), and a callback whose work returns a value is wrapped in `returns_none` (viser's callback
type allows only None or a coroutine).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

import numpy as np

from ...core import quaternion as quat

if TYPE_CHECKING:
    from viser import ClientHandle, GuiApi, SceneApi

    from ...core.design import Design
    from ...core.presets import Preset, PresetStore
    from ..linkhub import LinkHub
    from ..live import LiveSim
    from ..options import AppOptions
    from ..pacing import Pacer
    from ..preview import Preview
    from ..session import Update

__all__ = [
    "HOOKS",
    "NOTIFY_S",
    "Panel",
    "PanelContext",
    "PanelHooks",
    "Replay",
    "TabValues",
    "Value",
    "returns_none",
]

T = TypeVar("T")
E = TypeVar("E")

NOTIFY_S = 8.0  #: how long a panel's notification stays up unless it says otherwise (s)


def returns_none(fn: Callable[[E], object]) -> Callable[[E], None]:
    """`fn` as a viser callback: called with the event, its result dropped."""

    def callback(event: E) -> None:
        fn(event)

    return callback


class Value(Generic[T]):
    """One value shared by a tab's panels and threads: set by its owner, read or watched by anyone."""

    def __init__(self, initial: T):
        self._lock = threading.Lock()
        self._value = initial
        self._watchers: list[Callable[[T], None]] = []

    def get(self) -> T:
        with self._lock:
            return self._value

    def set(self, value: T) -> None:
        """Store `value`, then call every watcher with it on the caller's thread (so a watcher's
        page updates join the writer's batch, e.g. inside its `atomic()`)."""
        with self._lock:
            self._value = value
            watchers = tuple(self._watchers)
        for fn in watchers:
            fn(value)

    def watch(self, fn: Callable[[T], None]) -> None:
        """Call `fn(value)` after every `set` (quick, no network calls: any thread may be setting)."""
        with self._lock:
            self._watchers.append(fn)


@dataclass(frozen=True)
class Replay:
    """The pose the Review panel's replay shows in the 3D view at its cursor."""

    q: np.ndarray  #: recorded attitude (w, x, y, z)
    motor_rps: np.ndarray  #: the four motors' absolute speeds (rps), zero while the replay stands still
    q_ref: np.ndarray  #: recorded reference attitude (w, x, y, z), drawn as the ghost


@dataclass(frozen=True)
class TabValues:
    """What one panel of a tab publishes for the others (each has one writer, named here)."""

    #: the reference attitude (w, x, y, z) the tab's live simulation flies; written by the Fly panel
    reference: Value[np.ndarray] = field(default_factory=lambda: Value(quat.IDENTITY.copy()))
    #: the vehicle shown beside the simulation in the 3D scene, or None; written by the Vehicle panel
    followed: Value[str | None] = field(default_factory=lambda: Value(None))
    #: the newest finished MCAP recording of this tab (a path), or None; written by the Vehicle panel
    recording: Value[str | None] = field(default_factory=lambda: Value(None))
    #: the vehicle picked in the Vehicle tab's dropdown (followed or not), or None; written by the
    #: Vehicle panel
    selected: Value[str | None] = field(default_factory=lambda: Value(None))
    #: the replay's pose while the Review panel drives the 3D view, else None; written by the Review
    #: panel, drawn by the Fly panel (it owns the scene) and Tab.scene_source
    replay: Value[Replay | None] = field(default_factory=lambda: Value(None))


@dataclass(frozen=True)
class PanelContext:
    """What a panel may use of its tab and of the app (see the module doc)."""

    gui: GuiApi  #: the tab's viser GuiApi (panels add their controls to it)
    scene: SceneApi  #: the tab's viser SceneApi
    client: ClientHandle  #: the tab's viser ClientHandle, for the page-level helpers (frame_cap, flush) only
    client_id: int  #: viser's id of the tab ("tab N" in the push history)
    options: AppOptions
    store: PresetStore  #: presets on disk, shared by every tab
    #: (preset, design, preview) of the tab's session, read together under its lock
    snapshot: Callable[[], tuple[Preset, Design, Preview]]
    loaded: Callable[[], Preset]  #: the preset the tab loaded last (what "reset" returns to)
    modified: Callable[[], bool]  #: whether the design differs from the loaded preset
    #: (loaded preset, (key, loaded value, current value) of every field that differs from it,
    #: current preset, design), read together under the session's lock (Compare)
    comparison: Callable[[], tuple[Preset, list[tuple[str, float, float]], Preset, Design]]
    saved_as: Callable[[Preset], None]  #: Save as wrote the design as this preset (now the loaded one)
    load: Callable[[Preset], Update]  #: load a preset into the tab (renders it)
    #: design with another preset's numbers, keeping the loaded one (Compare and Reset refer to it)
    apply_preset: Callable[[Preset], Update]
    #: (preset name, author) to announce with the tab's design (a modified design is the user's)
    provenance: Callable[[], tuple[str, str]]
    hub: Callable[[], LinkHub | None]  #: the shared link, None until (or unless) it is up
    live: Callable[[], LiveSim | None]  #: the tab's live simulation, None until warm
    scene_held: Callable[[], bool]  #: True while a Tune edit's answer is on its way (tab.SCENE_HOLD_S)
    scene_source: Callable[[], tuple[np.ndarray, np.ndarray] | None]  #: (q, motor rps) of the simulation
    atomic: Callable[[], AbstractContextManager]  #: viser's atomic(): updates sent together
    download: Callable[..., Any]  #: send_file_download(name, bytes, save_immediately=...) to this tab
    presets_changed: Callable[[], None]  #: tell every tab that presets on disk changed
    add_notification: Callable[..., Any]  #: viser's client.add_notification (use `notify`)
    #: the tab's stream pacing (app/pacing.py): a streamed update (poses, live charts) is sent only
    #: when `pacer.ready()`, followed by `pacer.mark()`; answers to the user's edits never ask
    pacer: Pacer | None = None
    values: TabValues = field(default_factory=TabValues)

    def notify(self, title: str, body: str, color: str | None = None, seconds: float = NOTIFY_S) -> None:
        """A notification on this tab's page (closes itself after `seconds`)."""
        self.add_notification(title, body, color=color, auto_close_seconds=seconds)

    def design(self) -> Design:
        """The tab's current design (from one snapshot)."""
        return self.snapshot()[1]

    def preset(self) -> Preset:
        """The tab's current preset (the values being edited, from one snapshot)."""
        return self.snapshot()[0]


class Panel(Protocol):
    """What a tab calls on each of its panels (`PanelHooks` is every hook doing nothing)."""

    def answer_ids(self) -> tuple[list[str], list[str]]:
        """(inputs, marks): the controls whose edits the page answers at once (app/frame_cap.py)."""
        ...

    def on_design(self, design: Design) -> None:
        """After every design the tab accepted."""
        ...

    def on_ready(self, error: str | None) -> None:
        """Warm-up ended (`error` is why it failed, else None)."""
        ...

    def on_link_event(self, kind: str, name: str, data: Any) -> None:
        """A vehicle appeared or vanished ("vehicles", alive) or published gains ("gains", gain
        set); on Zenoh's threads: quick, no network calls."""
        ...

    def on_presets_changed(self) -> None:
        """Some tab changed the presets on disk."""
        ...

    def on_identity(self, author: str, group: str) -> None:
        """The browser's remembered author and lab group (once per page load)."""
        ...

    def close(self) -> None:
        """The tab closed: stop the panel's threads."""
        ...


#: the names of the hooks of `Panel` (a panel method named like one of them but not exactly is a typo)
HOOKS = ("answer_ids", "on_design", "on_ready", "on_link_event", "on_presets_changed", "on_identity", "close")


class PanelHooks:
    """Every `Panel` hook doing nothing: a panel subclasses this and overrides the ones it needs."""

    def answer_ids(self) -> tuple[list[str], list[str]]:
        return [], []

    def on_design(self, design: Design) -> None:
        pass

    def on_ready(self, error: str | None) -> None:
        pass

    def on_link_event(self, kind: str, name: str, data: Any) -> None:
        pass

    def on_presets_changed(self) -> None:
        pass

    def on_identity(self, author: str, group: str) -> None:
        pass

    def close(self) -> None:
        pass
