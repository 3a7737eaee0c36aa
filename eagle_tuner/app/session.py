"""One tab's tuning session: the values being edited, the last valid design and its preview.

No viser here: the page posts ``set(key, value)`` and renders the returned `Update`. A value the
core refuses (ParameterError / DesignError with .field/.value/.expected) leaves everything as it
was, and the update says which field and why, so the page can put the field back and show the
reason. One lock per session: viser runs callbacks of one tab concurrently on a thread pool.
"""

from __future__ import annotations

import dataclasses
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..core.design import ControlSpec, Design, DesignError, ObserverSpec, Weights, design
from ..core.params import ParameterError
from ..core.presets import Preset
from .fields import BY_KEY, LINKED
from .preview import Preview, linear_step

__all__ = ["FieldError", "Update", "TuningSession", "get_value", "with_value"]

_VEC = re.compile(r"^(control|observer)\.(\w+)\[(\d)\]$")


@dataclass(frozen=True)
class FieldError:
    field: str  #: the key the user edited
    value: object
    expected: str
    core_field: str  #: what the core named (may be a derived check, e.g. "control.Q")

    @property
    def message(self) -> str:
        return f"{self.field} = {self.value!r} refused: expected {self.expected}"


@dataclass(frozen=True, eq=False)
class Update:
    ok: bool
    values: dict  #: every key -> value after the change (the last valid ones on error)
    changed: tuple[str, ...]  #: keys whose value changed (a linked twin included)
    design: Design
    preview: Preview
    error: FieldError | None = None


def get_value(preset: Preset, key: str) -> float:
    m = _VEC.match(key)
    if m:
        section, name, i = m.group(1), m.group(2), int(m.group(3))
        if section == "control":
            vec = {
                "Q": preset.control.weights.Q,
                "R": preset.control.weights.R,
                "u_max": preset.control.u_max,
            }[name]
        else:
            vec = {"process": preset.observer.process, "sensor": preset.observer.sensor}[name]
        return float(vec[i])
    if key == "control.fs":
        return float(preset.control.fs)
    section, _, name = key.partition(".")
    return float(getattr(getattr(preset.params, section), name))


def with_value(preset: Preset, key: str, value: float) -> Preset:
    """The preset with one field changed; raises the core's ParameterError / DesignError."""
    m = _VEC.match(key)
    if key == "control.fs":
        c = preset.control
        return dataclasses.replace(preset, control=ControlSpec(fs=value, weights=c.weights, u_max=c.u_max))
    if m:
        section, name, i = m.group(1), m.group(2), int(m.group(3))
        if section == "control":
            c = preset.control
            cur = {"Q": c.weights.Q, "R": c.weights.R, "u_max": c.u_max}
            vec = np.array(cur[name], dtype=float)
            vec[i] = value
            cur[name] = vec
            return dataclasses.replace(
                preset, control=ControlSpec(fs=c.fs, weights=Weights(cur["Q"], cur["R"]), u_max=cur["u_max"])
            )
        o = preset.observer
        cur = {"process": o.process, "sensor": o.sensor}
        vec = np.array(cur[name], dtype=float)
        vec[i] = value
        cur[name] = vec
        return dataclasses.replace(
            preset, observer=ObserverSpec(process=cur["process"], sensor=cur["sensor"], form=o.form)
        )
    return dataclasses.replace(preset, params=preset.params.replace(key, value))


class TuningSession:
    """Edits on top of a loaded preset; thread-safe; the design is always the last valid one."""

    def __init__(self, preset: Preset, *, previewer: Callable[[Design], Preview] = linear_step):
        self._lock = threading.RLock()
        self._previewer = previewer
        self.link_roll_pitch = True
        self._load(preset)

    def _load(self, preset: Preset) -> Update:
        d = preset.design()  # a preset that does not design is refused by whoever loads it
        p = self._previewer(d)
        with self._lock:
            self.loaded = preset
            self.current = preset
            self.design = d
            self.preview = p
            self.generation = getattr(self, "generation", 0) + 1
            return Update(True, self.values(), tuple(BY_KEY), d, p)

    def load(self, preset: Preset) -> Update:
        """Replace the session by a preset (raises the core's DesignError if it does not design)."""
        return self._load(preset)

    def reset(self) -> Update:
        return self._load(self.loaded)

    def set_previewer(self, previewer: Callable[[Design], Preview]) -> None:
        with self._lock:
            self._previewer = previewer
            self.preview = previewer(self.design)

    def values(self) -> dict[str, float]:
        with self._lock:
            return {k: get_value(self.current, k) for k in BY_KEY}

    def set(self, key: str, value) -> Update:
        """Change one field (and its linked twin); on refusal nothing changes."""
        if key not in BY_KEY:
            raise KeyError(key)
        with self._lock:
            keys = [key]
            twin = LINKED.get(key)
            if self.link_roll_pitch and twin is not None:
                keys.append(twin)
            try:
                if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                    raise ParameterError(key, value, "a number")
                candidate = self.current
                for k in keys:
                    candidate = with_value(candidate, k, float(value))
                d = design(candidate.params, candidate.control, candidate.observer)
                p = self._previewer(d)
            except (ParameterError, DesignError) as e:
                err = FieldError(key, value, e.expected, e.field)
                return Update(False, self.values(), (), self.design, self.preview, err)
            before = self.values()
            self.current, self.design, self.preview = candidate, d, p
            after = self.values()
            changed = tuple(k for k in after if after[k] != before[k])
            return Update(True, after, changed, d, p)

    def set_observer_form(self, form) -> Update:
        """Predictor or current observer (docs/protocol.md); refused like any field if not one of them."""
        with self._lock:
            o = self.current.observer
            try:
                spec = ObserverSpec(process=o.process, sensor=o.sensor, form=form)
                candidate = dataclasses.replace(self.current, observer=spec)
                d = design(candidate.params, candidate.control, candidate.observer)
                p = self._previewer(d)
            except (ParameterError, DesignError) as e:
                return Update(
                    False,
                    self.values(),
                    (),
                    self.design,
                    self.preview,
                    FieldError("observer.form", form, e.expected, e.field),
                )
            self.current, self.design, self.preview = candidate, d, p
            return Update(True, self.values(), (), d, p)

    def snapshot(self) -> tuple[Preset, Design, Preview]:
        with self._lock:
            return self.current, self.design, self.preview

    def diff_from_loaded(self) -> list[tuple[str, float, float]]:
        """(key, loaded value, current value) for every field that differs from the loaded preset."""
        with self._lock:
            return [
                (k, get_value(self.loaded, k), get_value(self.current, k))
                for k in BY_KEY
                if get_value(self.loaded, k) != get_value(self.current, k)
            ]
