"""What the Vehicle tab's sections (history, step, model) use of the Vehicle panel that builds them.

A Protocol, not an import of panels/vehicle.py: that module imports the sections, so importing it
back would be a cycle (tests/test_import_cycles.py). One Protocol for the three sections, so a
member the panel offers is declared once; each section uses the part it needs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from ..linkhub import LinkHub
    from .context import PanelContext

__all__ = ["VehicleHost"]


class VehicleHost(Protocol):
    """The Vehicle panel (panels/vehicle.py's VehiclePanel) as its sections see it."""

    @property
    def ctx(self) -> PanelContext: ...
    @property
    def hub(self) -> LinkHub | None: ...
    def need_vehicle(self) -> str | None: ...
    def notify(self, title: str, body: str, color: str | None = None) -> None: ...
    def tab_label(self) -> str: ...
    def audit_source(self) -> str: ...
    def refresh_status(self) -> None: ...
    def gainset(self) -> dict: ...
    def active(self, name: str) -> dict | None: ...
    def confirm_push(
        self,
        name: str,
        gs: dict,
        *,
        title: str = "",
        button: str = "",
        note: str = "",
        on_go: Callable[[], None] | None = None,
        action: str = "re-push",
    ) -> None: ...
    def do_push(self, name: str, gs: dict, *, by: str | None = None) -> None: ...
