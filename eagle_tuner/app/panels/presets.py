"""The "Presets" panel: presets on disk by lab group, load, save as, compare with the loaded one,
upload/download preset files, download the current design as GainSet JSON and C header.

Presets on disk are shared by every tab (`shared.store`); what a tab loads is its own. Bad files
and names end as a notification naming the field and what was expected; nothing changes.
"""

from __future__ import annotations

import dataclasses

from ...core import export
from ...core import gainset as gs_mod
from ...core import presets as presets_mod
from ...core.design import DesignError
from ...core.model import STATE_NAMES
from ...core.params import ParameterError
from ..fields import BY_KEY
from ..render import matrix_markdown

__all__ = ["PresetsPanel", "compare_markdown", "listing_markdown"]


def listing_markdown(entries) -> str:
    groups: dict[str, list[str]] = {}
    for e in entries:
        groups.setdefault(e.group, []).append(e.name + (" (shipped)" if e.builtin else ""))
    if not groups:
        return "no presets found"
    return "\n".join(f"- **{g}**: {', '.join(names)}" for g, names in sorted(groups.items()))


def compare_markdown(session) -> str:
    """Current design against the loaded preset: changed fields, spectral radius, K difference."""
    loaded = session.loaded
    diff = session.diff_from_loaded()
    name = f"{loaded.meta.group}/{loaded.meta.name}"
    if not diff:
        return f"The current design equals the loaded preset **{name}**."
    rows = "".join(f"|{BY_KEY[k].label}|{a:.6g}|{b:.6g}|\n" for k, a, b in diff)
    d0, d1 = loaded.design(), session.design
    dK = matrix_markdown(d1.K - d0.K, ("ux", "uy", "uz"), STATE_NAMES)
    return (
        f"Changed from **{name}**:\n\n|field|loaded|current|\n|---|---|---|\n{rows}\n"
        f"spectral radius {d0.spectral_radius:.5f} -> {d1.spectral_radius:.5f}\n\n**K current - K loaded**\n\n{dK}"
    )


class PresetsPanel:
    def __init__(self, tab):
        self.tab = tab
        gui = tab.client.gui
        self.store = tab.shared.store
        self.loaded = gui.add_markdown("")
        self.choice = gui.add_dropdown("preset", ("-",), initial_value="-")
        self.load = gui.add_button("Load")
        self.load.on_click(self._on_load)
        self.listing = gui.add_markdown("")
        with gui.add_folder("Save as"):
            meta = tab.session.current.meta
            self.name = gui.add_text("name", f"{meta.name}-tuned")
            self.group = gui.add_text("lab group", meta.group)
            self.author = gui.add_text("author", meta.author)
            self.description = gui.add_text("description", meta.description, multiline=True)
            self.save = gui.add_button("Save preset")
            self.save.on_click(self._on_save)
        self.compare = gui.add_button("Compare with loaded preset")
        self.compare.on_click(self._on_compare)
        self.comparison = gui.add_markdown("")
        self.upload = gui.add_upload_button(
            "Upload preset (.toml)", mime_type=".toml,text/plain,application/toml"
        )
        self.upload.on_upload(self._on_upload)
        self.downloads = gui.add_button_group("download", ("Preset .toml", "GainSet .json", "C header .h"))
        self.downloads.on_click(self._on_download)
        self.refresh()

    def _notify(self, title: str, body: str, color: str | None = None) -> None:
        self.tab.client.add_notification(title, body, color=color, auto_close_seconds=8.0)

    def refresh(self) -> None:
        entries = self.store.entries()
        refs = tuple(f"{e.group}/{e.name}" for e in entries) or ("-",)
        current = self.choice.value
        self.choice.options = refs
        m = self.tab.session.loaded.meta
        mine = f"{m.group}/{m.name}"
        self.choice.value = current if current in refs else (mine if mine in refs else refs[0])
        self.listing.content = listing_markdown(entries)
        self.loaded.content = f"loaded: **{mine}** ({m.author or 'no author'}): {m.description}"

    # -- actions (pool threads) --------------------------------------------------------------
    def _on_load(self, event) -> None:
        ref = self.choice.value
        try:
            preset = self.store.load(ref)
            self.tab.load(preset)
        except (presets_mod.PresetError, DesignError, ParameterError) as e:
            self._notify("Preset not loaded", str(e), "red")
            return
        self.refresh()
        self._notify("Preset loaded", ref, "green")

    def _on_save(self, event) -> None:
        current = self.tab.session.current
        try:
            meta = presets_mod.PresetMeta(
                name=self.name.value.strip(),
                group=self.group.value.strip(),
                author=self.author.value.strip(),
                description=self.description.value.strip(),
            )
            path = self.store.save(dataclasses.replace(current, meta=meta))
        except (presets_mod.PresetError, OSError) as e:
            self._notify("Preset not saved", str(e), "red")
            return
        for tab in self.tab.shared.each_tab():  # presets on disk are shared: every tab's list changes
            panel = tab.panels.get("Presets")
            if panel is not None:
                panel.refresh()
        self._notify("Preset saved", f"{meta.group}/{meta.name} -> {path}", "green")

    def _on_compare(self, event) -> None:
        self.comparison.content = compare_markdown(self.tab.session)

    def _on_upload(self, event) -> None:
        f = event.target.value
        try:
            text = f.content.decode("utf-8")
            preset = presets_mod.loads(text, path=f.name)
            self.tab.load(preset)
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

    def _on_download(self, event) -> None:
        which = event.target.value
        current = self.tab.session.current
        name = current.meta.name
        if which == "Preset .toml":
            self.tab.client.send_file_download(f"{name}.toml", presets_mod.dumps(current).encode("utf-8"))
            return
        gs = gs_mod.build(self.tab.session.design, preset=name, author=current.meta.author)
        if which == "GainSet .json":
            self.tab.client.send_file_download(
                f"gains-{gs['id']}.json", export.gainset_json(gs).encode("utf-8")
            )
        else:
            self.tab.client.send_file_download(
                f"eagle_gains_{gs['id']}.h", export.c_header(gs).encode("utf-8")
            )
