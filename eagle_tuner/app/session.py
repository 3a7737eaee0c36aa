"""One tab's tuning session: the values being edited, the last valid design and its preview.

No viser here: the page posts ``set(key, value)`` and renders the returned `Update`. A value the
core refuses (ParameterError / DesignError with .field/.value/.expected) leaves everything as it
was, and the update says which field and why, so the page can put the field back and show the
reason. One lock per session: viser runs callbacks of one tab concurrently on a thread pool.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from ..core.design import Design, DesignError, ObserverForm, ObserverSpec, design
from ..core.params import ParameterError
from ..core.presets import Preset
from .fields import BY_KEY, LINKED
from .preview import Preview, linear_step

__all__ = ["FieldRefusal", "Update", "TuningSession"]


@dataclass(frozen=True)
class FieldRefusal:
    field: str  #: the key the user edited
    value: object
    expected: str
    core_field: str  #: what the core named (may be a derived check, e.g. "control.Q")
    #: Another field the core refused because of this edit ("motor.V_min = 1.11" when V_max was
    #: typed below it, "airframe.Ixx = 0.0321" when Izz broke the triangle inequality), else "".
    cause: str = ""

    @property
    def reason(self) -> str:
        """Why, after "refused: ": what was expected, and of which field when it was another."""
        return (
            f"{self.cause} would fail, expected {self.expected}"
            if self.cause
            else f"expected {self.expected}"
        )

    @property
    def message(self) -> str:
        return f"{self.field} = {self.value!r} refused: {self.reason}"


def _cause(key: str, e: ParameterError | DesignError) -> str:
    """The other field a refusal is about, with its value ("" when it is the edited field itself
    or a check on its whole vector, e.g. control.Q for control.Q[0])."""
    if e.field == key or key.startswith(e.field + "["):
        return ""
    v = e.value
    if isinstance(v, (int, float, np.floating)) and not isinstance(v, bool):
        return f"{e.field} = {float(v):g}"
    return e.field


@dataclass(frozen=True, eq=False)
class Update:
    ok: bool
    values: dict  #: every key -> value after the change (the last valid ones on error)
    changed: tuple[str, ...]  #: keys whose value changed (a linked twin included)
    design: Design
    preview: Preview
    error: FieldRefusal | None = None


class TuningSession:
    """Edits on top of a loaded preset; thread-safe; the design is always the last valid one.

    `loaded` is the preset as it came from its file (what "Reset" returns to and "Compare" compares
    with); `current` is what the tab designs with. `load` replaces both; `apply` (auto-tune's best
    weights, the fit's proposed update) and `set` change only `current`.
    """

    def __init__(self, preset: Preset, *, previewer: Callable[[Design], Preview] = linear_step):
        self._lock = threading.RLock()
        self._previewer = previewer
        self._values_cache: dict[int, tuple[Preset, dict[str, float]]] = {}  # see _values_of
        self.link_roll_pitch = True
        #: The "responsiveness" master: Q is this many times the Q the user last set entry by entry.
        self.responsiveness = 1.0
        self._load(preset)

    def _load(self, preset: Preset, current: Preset | None = None) -> Update:
        cur = current if current is not None else preset
        d = cur.design()  # a preset that does not design is refused by whoever loads it
        p = self._previewer(d)
        with self._lock:
            self.loaded = preset
            self.current = cur
            self.design = d
            self.preview = p
            self.responsiveness = 1.0
            self.generation = getattr(self, "generation", 0) + 1
            return Update(True, self.values(), tuple(BY_KEY), d, p)

    def load(self, preset: Preset) -> Update:
        """Replace the session by a preset (raises the core's DesignError if it does not design)."""
        return self._load(preset)

    def restore(self, loaded: Preset, current: Preset, responsiveness: float = 1.0) -> Update:
        """Back to a draft kept from before a reload: its file's preset and the edits on top."""
        with self._lock:
            up = self._load(loaded, current)
            self.responsiveness = float(responsiveness)
            return up

    def reset(self) -> Update:
        """Back to the loaded preset's file values (not to weights applied since)."""
        return self._load(self.loaded)

    def apply(self, preset: Preset) -> Update:
        """Design with `preset`'s numbers (keeping the loaded preset and the current metadata);
        raises the core's DesignError if it does not design."""
        with self._lock:
            candidate = dataclasses.replace(preset, meta=self.current.meta)
            d = candidate.design()
            p = self._previewer(d)
            before = self.values()
            self.current, self.design, self.preview = candidate, d, p
            self.responsiveness = 1.0
            after = self.values()
            changed = tuple(k for k in after if after[k] != before[k])
            return Update(True, after, changed, d, p)

    def saved_as(self, preset: Preset) -> None:
        """The current design was saved as `preset` (same numbers, new metadata): it is now the
        loaded preset, so Compare and Reset refer to the saved file."""
        with self._lock:
            self.loaded = self.current = dataclasses.replace(self.current, meta=preset.meta)
            self.responsiveness = 1.0

    def set_previewer(self, previewer: Callable[[Design], Preview]) -> None:
        with self._lock:
            self._previewer = previewer
            self.preview = previewer(self.design)

    def values(self) -> dict[str, float]:
        with self._lock:
            return dict(self._values_of(self.current))

    def _values_of(self, preset: Preset) -> dict[str, float]:
        # Every field of a preset (Preset.get parses each key path, ~0.2 ms for all): asked several
        # times per edit, of the same two frozen presets (current and loaded), so kept for them.
        cache = self._values_cache
        hit = cache.get(id(preset))
        if hit is not None and hit[0] is preset:
            return hit[1]
        values = {k: preset.get(k) for k in BY_KEY}
        if len(cache) > 4:
            cache.clear()
        cache[id(preset)] = (preset, values)
        return values

    def set(self, key: str, value: object) -> Update:
        """Change one field (and its linked twin); on refusal nothing changes.

        `value` is a number, or the text a user typed (parsed by `Field.parse`: exactly as typed,
        or refused naming the accepted range; never clamped). A refusal names what was given (the
        text as typed) and, when the core refused another field because of it (V_min < V_max, the
        triangle inequality of the inertias), that field and its value.
        """
        if key not in BY_KEY:
            raise KeyError(key)
        with self._lock:
            keys = [key]
            twin = LINKED.get(key)
            if self.link_roll_pitch and twin is not None:
                keys.append(twin)
            given = value
            try:
                if isinstance(value, str):  # typed text: parsed as typed, refused outside the range
                    value = BY_KEY[key].parse(value)
                if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                    raise ParameterError(key, value, "a number")
                candidate = self.current
                for k in keys:
                    candidate = candidate.with_value(k, float(value))
                return self._commit(candidate)
            except (ParameterError, DesignError) as e:
                err = FieldRefusal(key, given, e.expected, e.field, _cause(key, e))
                return Update(False, self.values(), (), self.design, self.preview, err)

    def set_responsiveness(self, factor: float | str) -> Update:
        """The master: Q scaled by factor / the current factor (R kept), so Q weighs against R
        `factor` times as much as the entries the user set; refused like a field if not in [0.01, 100]."""
        with self._lock:
            try:
                f = float(factor)
                if not (0.01 <= f <= 100.0):
                    raise ParameterError("responsiveness", factor, "a factor in [0.01, 100]")
                Q = np.asarray(self.current.control.weights.Q) * (f / self.responsiveness)
                up = self._commit(self.current.with_value("control.Q", Q))
                self.responsiveness = f
                return up
            except (ParameterError, DesignError, TypeError, ValueError) as e:
                expected = getattr(e, "expected", "a factor in [0.01, 100]")
                err = FieldRefusal("responsiveness", factor, expected, getattr(e, "field", "responsiveness"))
                return Update(False, self.values(), (), self.design, self.preview, err)

    def _commit(self, candidate: Preset) -> Update:
        d = design(candidate.params, candidate.control, candidate.observer)
        p = self._previewer(d)
        before = self.values()
        self.current, self.design, self.preview = candidate, d, p
        after = self.values()
        changed = tuple(k for k in after if after[k] != before[k])
        return Update(True, after, changed, d, p)

    def set_observer_form(self, form: str) -> Update:
        """Predictor or current observer (docs/protocol.md); refused like any field if not one of them."""
        with self._lock:
            o = self.current.observer
            try:
                # Any text: ObserverSpec refuses one that is not an ObserverForm.
                spec = ObserverSpec(process=o.process, sensor=o.sensor, form=cast(ObserverForm, form))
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
                    FieldRefusal("observer.form", form, e.expected, e.field),
                )
            self.current, self.design, self.preview = candidate, d, p
            return Update(True, self.values(), (), d, p)

    def snapshot(self) -> tuple[Preset, Design, Preview]:
        with self._lock:
            return self.current, self.design, self.preview

    def comparison(self) -> tuple[Preset, list[tuple[str, float, float]], Preset, Design]:
        """(loaded preset, `diff_from_loaded`, current preset, design), read together under the
        lock: Compare never mixes an edit's new values with the fields of the one before."""
        with self._lock:
            return self.loaded, self.diff_from_loaded(), self.current, self.design

    def modified(self) -> bool:
        """The current design differs from the loaded preset's file (any field or the observer form)."""
        with self._lock:
            return bool(self.diff_from_loaded()) or self.current.observer.form != self.loaded.observer.form

    def diff_from_loaded(self) -> list[tuple[str, float, float]]:
        """(key, loaded value, current value) for every field that differs from the loaded preset."""
        with self._lock:
            loaded, current = self._values_of(self.loaded), self._values_of(self.current)
            return [(k, loaded[k], current[k]) for k in BY_KEY if loaded[k] != current[k]]
