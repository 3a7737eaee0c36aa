"""The Vehicle tab's push history: which GainSet was active on the selected vehicle when, pushed by
which tab and author, from which preset (app/push_history.py keeps it for all tabs), the
vehicle's model updates between them, with a re-push of an earlier set through the same confirmation as Push."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import viser

    from ..push_history import HistoryEntry, ModelEntry
    from .vehicle_host import VehicleHost


__all__ = ["HistorySection", "history_markdown"]

NONE = "(choose an earlier set)"


def _when(t: float) -> str:
    return time.strftime("%H:%M:%S", time.localtime(t))


def history_markdown(
    entries: Sequence[HistoryEntry], active_id: str | None, me: str, models: Sequence[ModelEntry] = ()
) -> str:
    """Oldest first, one row per time a set became active, and one per model update of the
    vehicle (`models`: push_history.ModelEntry), in time order; `me` marks this tab's own actions."""
    if not entries and not models:
        return "no push seen yet on this vehicle"

    def who(by: str) -> str:
        return f"{by} (this tab)" if by.split(" (")[0] == me else by

    rows = []
    for i, e in enumerate(entries, 1):
        now = " ← active" if i == len(entries) and e.id == active_id else ""
        rows.append(
            (
                e.since,
                f"| {i} | {_when(e.since)} | `{e.id}`{now} | {e.preset or '-'} | {e.author or '-'} | {who(e.by)} |",
            )
        )
    for m in models:
        rows.append(
            (
                m.since,
                f"| model | {_when(m.since)} | **model update** `{m.previous_id or '?'}` → `{m.model_id}` "
                f"| {m.source or '-'} | - | {who(m.by)} |",
            )
        )
    rows.sort(key=lambda r: r[0])  # stable: a set and a model update of the same instant keep order
    head = "| # | active since | GainSet | preset | author | pushed by |\n|---|---|---|---|---|---|\n"
    return head + "\n".join(r for _, r in rows)


class HistorySection:
    def __init__(self, panel: VehicleHost, gui: viser.GuiApi) -> None:
        self.panel = panel
        self._shown: tuple = ()
        with gui.add_folder("Push history", expand_by_default=True):
            self.table = gui.add_markdown("no vehicle selected")
            self.choice = gui.add_dropdown("earlier set", (NONE,), initial_value=NONE)
            self.repush = gui.add_button("Re-push selected set…")
        self.repush.on_click(self._on_repush)

    def _key(self, e: HistoryEntry, i: int) -> str:
        return f"#{i} {e.id} ({e.preset or '-'}, {e.by})"

    def refresh(self, name: str | None) -> None:
        """Called by the panel's loop (4 Hz): redraw only when the history or the active set changed."""
        hub = self.panel.hub
        if hub is None or name is None:
            return
        entries = hub.pushes(name)
        models = hub.models(name)
        active = hub.active_gains(name, refresh=False)
        aid = active.get("id") if active else None
        shown = (
            name,
            aid,
            tuple((e.id, e.since) for e in entries),
            tuple((m.model_id, m.since) for m in models),
        )
        if shown == self._shown:
            return
        self._shown = shown
        self.table.content = history_markdown(entries, aid, self.panel.tab_label(), models)
        keys = [self._key(e, i) for i, e in enumerate(entries, 1)]
        current = self.choice.value
        self.choice.options = (NONE, *reversed(keys))  # newest first: the likely choice is recent
        if current in keys:
            self.choice.value = current  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter

    def _on_repush(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        panel = self.panel
        name = panel.need_vehicle()
        hub = panel.hub
        if name is None or hub is None:  # need_vehicle said why
            return
        entries = hub.pushes(name)

        pick = next((e for i, e in enumerate(entries, 1) if self._key(e, i) == self.choice.value), None)
        if pick is None:
            panel.notify("Choose a set first", "pick an earlier set in the history's list", "yellow")
            return
        gs = pick.gainset
        panel.confirm_push(
            name,
            gs,
            title=f"Re-push gains to {name}?",
            button=f"Re-push {gs['id']} to {name}",
            note=f"Re-push the set made active at {_when(pick.since)} by {pick.by} "
            f"(preset {pick.preset or '-'}, author {pick.author or '-'}).",
            on_go=lambda: panel.do_push(name, gs, by=f"{panel.tab_label()} (re-push)"),
        )
