"""The "Presets" panel: presets on disk by lab group, load, save as, compare with the loaded one,
upload/download preset files, download the current design as GainSet JSON and C header.

Presets on disk are shared by every tab (`shared.store`); what a tab loads is its own. Bad files
and names end as a notification naming the field and what was expected; nothing changes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import TYPE_CHECKING

from ...core import export
from ...core import gainset as gs_mod
from ...core import presets as presets_mod
from ...core.design import DesignError
from ...core.model import STATE_NAMES
from ...core.params import ParameterError
from ..fields import BY_KEY
from ..render import matrix_html, matrix_markdown
from .context import PanelContext, PanelHooks

if TYPE_CHECKING:
    from pathlib import Path

    import viser

    from ...core.design import Design
    from ..session import TuningSession

    #: (loaded preset, (key, loaded value, current value) of each changed field, current preset, design)
    Comparison = tuple[presets_mod.Preset, list[tuple[str, float, float]], presets_mod.Preset, Design]

__all__ = ["PresetsPanel", "compare_markdown", "compare_parts", "listing_markdown"]


def listing_markdown(entries: Iterable[presets_mod.PresetEntry]) -> str:
    groups: dict[str, list[str]] = {}
    for e in entries:
        groups.setdefault(e.group, []).append(e.name + (" (shipped)" if e.builtin else ""))
    if not groups:
        return "no presets found"
    return "\n".join(f"- **{g}**: {', '.join(names)}" for g, names in sorted(groups.items()))


def _of(session: TuningSession) -> Comparison:
    """(loaded, changed fields, current preset, design) of a TuningSession, read together."""
    return session.comparison()


def compare_markdown(session: TuningSession) -> str:
    """The comparison as markdown with the K difference as a markdown table (text only)."""
    text, d0, d1 = _compare(*_of(session))
    if d0 is None or d1 is None:  # both or neither
        return text
    return (
        text
        + "\n\n**K current - K loaded**\n\n"
        + matrix_markdown(d1.K - d0.K, ("ux", "uy", "uz"), STATE_NAMES)
    )


def compare_parts(session: TuningSession) -> tuple[str, str]:
    """(markdown, HTML of the K difference): the page shows the matrix as an HTML table that fits."""
    return _parts(*_of(session))


def _parts(
    loaded: presets_mod.Preset,
    diff: list[tuple[str, float, float]],
    current: presets_mod.Preset,
    design: Design,
) -> tuple[str, str]:
    text, d0, d1 = _compare(loaded, diff, current, design)
    if d0 is None or d1 is None:  # both or neither
        return text, ""
    dK = matrix_html(d1.K - d0.K, ("ux", "uy", "uz"), STATE_NAMES)
    return text, "<div><b>K current - K loaded</b></div>" + dK


def _compare(
    loaded: presets_mod.Preset,
    diff: list[tuple[str, float, float]],
    current: presets_mod.Preset,
    design: Design,
) -> tuple[str, Design | None, Design | None]:
    """Current design against the loaded preset's file: changed fields (values, not log10),
    observer form, spectral radius, K difference."""
    name = f"{loaded.meta.group}/{loaded.meta.name}"
    form0, form1 = loaded.observer.form, current.observer.form
    if not diff and form0 == form1:
        return f"The current design equals the loaded preset **{name}**.", None, None
    rows = "".join(f"|{BY_KEY[k].name} (`{k}`)|{a:.6g}|{b:.6g}|\n" for k, a, b in diff)
    if form0 != form1:
        rows += f"|observer form|{form0}|{form1}|\n"
    d0, d1 = loaded.design(), design
    text = (
        f"Changed from **{name}** (its file):\n\n|field|loaded|current|\n|---|---|---|\n{rows}\n"
        f"spectral radius {d0.spectral_radius:.5f} -> {d1.spectral_radius:.5f}"
    )
    return text, d0, d1


class PresetsPanel(PanelHooks):
    def __init__(self, ctx: PanelContext):
        self.ctx = ctx
        gui = ctx.gui
        self.store = ctx.store
        self.loaded = gui.add_markdown("")
        self.choice = gui.add_dropdown("preset", ("-",), initial_value="-")
        self.load = gui.add_button("Load")
        self.load.on_click(self._on_load)
        self.listing = gui.add_markdown("")
        with gui.add_folder("Save as"):
            # Not the loaded preset's author and group: a modified design is the user's. The
            # page fills in the author and group this browser last saved with (on_identity).
            meta = ctx.loaded().meta
            self.name = gui.add_text("name", f"{meta.name}-tuned")
            self.group = gui.add_text("lab group", "", hint="your lab group, e.g. group-3")
            self.author = gui.add_text("author", "", hint="you: remembered by this browser")
            self.description = gui.add_text(
                "description", f"modified from {meta.group}/{meta.name}", multiline=True
            )
            self.save = gui.add_button("Save preset")
            self.save.on_click(self._on_save)
        self.compare = gui.add_button("Compare with loaded preset")
        self.compare.on_click(self._on_compare)
        self.comparison = gui.add_markdown("")
        self.comparison_k = gui.add_html("")
        self.upload = gui.add_upload_button(
            "Upload preset (.toml)", mime_type=".toml,text/plain,application/toml"
        )
        self.upload.on_upload(self._on_upload)
        self.downloads = gui.add_button_group("download", ("Preset .toml", "GainSet .json", "C header .h"))
        self.downloads.on_click(self._on_download)
        self.refresh()

    def on_design(self, design: Design) -> None:
        """After every edit (tab.py): say in the "loaded" line once the design is modified."""
        modified = self.ctx.modified()
        if modified != getattr(self, "_modified", None):
            self._modified = modified
            self.refresh()

    def on_identity(self, author: str, group: str) -> None:
        """The author and group this browser last saved with (tab.py): prefill what is still empty."""
        if author and not self.author.value:
            self.author.value = author  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        if group and not self.group.value:
            self.group.value = group  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter

    def _notify(self, title: str, body: str, color: str | None = None) -> None:
        self.ctx.notify(title, body, color)

    def on_presets_changed(self) -> None:
        """A tab saved a preset: the list on disk changed."""
        self.refresh()

    def refresh(self) -> None:
        entries = self.store.entries()
        refs = tuple(f"{e.group}/{e.name}" for e in entries) or ("-",)
        current = self.choice.value
        self.choice.options = refs
        m = self.ctx.loaded().meta
        mine = f"{m.group}/{m.name}"
        self.choice.value = current if current in refs else (mine if mine in refs else refs[0])  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        self.listing.content = listing_markdown(entries)
        mod = " - **modified** in this tab (not saved)" if self.ctx.modified() else ""
        self.loaded.content = f"loaded: **{mine}** ({m.author or 'no author'}): {m.description}{mod}"

    # -- actions (pool threads) --------------------------------------------------------------
    def _on_load(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        ref = self.choice.value
        try:
            preset = self.store.load(ref)
            self.ctx.load(preset)
        except (presets_mod.PresetError, DesignError, ParameterError) as e:
            self._notify("Preset not loaded", str(e), "red")
            return
        self.refresh()
        self._notify("Preset loaded", ref, "green")

    def _on_save(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        current = self.ctx.preset()
        try:
            meta = presets_mod.PresetMeta(
                name=self.name.value.strip(),
                group=self.group.value.strip(),
                author=self.author.value.strip(),
                description=self.description.value.strip(),
            )
        except presets_mod.PresetError as e:
            self._notify("Preset not saved", str(e), "red")
            return
        preset = dataclasses.replace(current, meta=meta)
        existing = self.store.path_of(meta.group, meta.name)
        if existing.exists():
            self._confirm_overwrite(preset, existing, event.client)
            return
        self._save(preset, overwrite=False)

    def _confirm_overwrite(
        self, preset: presets_mod.Preset, path: Path, client: viser.ClientHandle | None
    ) -> None:
        """Saving over an existing name: ask first, with what is there now."""
        try:
            old = presets_mod.loads(path.read_text(encoding="utf-8"), path=path).meta
            what = f"by {old.author or 'no author'}, saved {old.created or 'at an unknown time'}"
        except (OSError, UnicodeDecodeError, presets_mod.PresetError) as e:
            what = f"unreadable: {e}"
        ref = f"{preset.meta.group}/{preset.meta.name}"
        gui = client.gui if client is not None else self.ctx.gui
        with gui.add_modal(f"Overwrite {ref}?") as modal:
            gui.add_markdown(f"**{ref}** exists ({what}).\n\nReplace it with the current design?")
            yes = gui.add_button(f"Overwrite {ref}", color="red")
            no = gui.add_button("Cancel")

        def _yes(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            modal.close()
            self._save(preset, overwrite=True)

        yes.on_click(_yes)
        no.on_click(lambda _e: modal.close())

    def _save(self, preset: presets_mod.Preset, *, overwrite: bool) -> None:
        meta = preset.meta
        try:
            path = self.store.save(preset, overwrite=overwrite)
        except (presets_mod.PresetError, OSError) as e:
            self._notify("Preset not saved", str(e), "red")
            return
        # The saved design is now the loaded preset of this tab (Compare and Reset refer to it),
        # and this browser remembers who saved it and for which group.
        self.ctx.saved_as(preset)
        self.ctx.presets_changed()  # presets on disk are shared: every tab's list changes
        verb = "overwritten" if overwrite else "saved"
        self._notify(f"Preset {verb}", f"{meta.group}/{meta.name} -> {path}", "green")

    def _on_compare(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        parts = _parts(*self.ctx.comparison())
        self.comparison.content, self.comparison_k.content = parts

    def _on_upload(self, event: viser.GuiEvent[viser.GuiUploadButtonHandle]) -> None:
        f = event.target.value
        try:
            text = f.content.decode("utf-8")
            preset = presets_mod.loads(text, path=f.name)
            self.ctx.load(preset)
        except UnicodeDecodeError:
            self._notify("Upload refused", f"{f.name}: expected a UTF-8 TOML preset file", "red")
            return
        except (presets_mod.PresetError, DesignError, ParameterError) as e:
            self._notify("Upload refused", str(e), "red")
            return
        self.refresh()
        self._notify(
            "Preset uploaded", f"{f.name}: {preset.meta.group}/{preset.meta.name} loaded in this tab", "green"
        )

    def _on_download(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:

        which = event.target.value
        current, design, _ = self.ctx.snapshot()
        name = current.meta.name
        # save_immediately: the browser saves the file and the toast closes itself (viser's
        # default leaves a link in a toast that never closes, stacking over the 3D view).
        send = self.ctx.download
        preset, author = self.ctx.provenance()
        if which == "Preset .toml":
            # The file is made now, of this design: `created` says when (an applied auto-tune or
            # fit result carried created = ""), and a modified design is the user's.
            meta = {"created": presets_mod.now_stamp()}
            if self.ctx.modified():
                meta["author"] = author
            text = presets_mod.dumps(current.with_meta(**meta))
            send(f"{name}.toml", text.encode("utf-8"), save_immediately=True)
            return
        gs = gs_mod.build(design, preset=preset, author=author)
        if which == "GainSet .json":
            send(f"gains-{gs['id']}.json", export.gainset_json(gs).encode("utf-8"), save_immediately=True)
        else:
            send(f"eagle_gains_{gs['id']}.h", export.c_header(gs).encode("utf-8"), save_immediately=True)
