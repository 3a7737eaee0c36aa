"""Preset files: one TOML file per preset, `presets/<group>/<name>.toml`.

Sections: ``[meta]`` (name, group, author, description, created), ``[airframe]``, ``[propeller]``,
``[motor]`` (the fields of `params`, SI units), ``[control]`` (fs, Q, R, u_max) and ``[observer]``
(process, sensor, form). The modelled inertias are written as ``"thin-rod"`` (I_prop = m_p D^2/12)
and ``"thin-ring"`` (I_m = m_r R_r^2), since TOML has no null.

Loading names the file and the field of any error and refuses unknown keys; saving is atomic
(temporary file + rename) and refuses names that could leave the presets folder. Loading a saved
preset gives back the same preset (floats are written with Python's shortest round-trip repr).

A preset file is untrusted input (shared between groups, uploaded on the page), so loading is
bounded and never raises anything but `PresetError`, one short line naming the file and field:
files over `MAX_FILE_BYTES`, nesting beyond `MAX_DEPTH`, arrays over `MAX_ARRAY`, strings over
`MAX_TEXT` characters and integers beyond `MAX_INT` are refused before any number is used; an
echoed value is cut to 80 characters; an unknown key's value is never echoed (a symlink to a
secret file must not print it), and a preset in a store that is a symlink leading out of its
presets folder is refused.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import functools
import json
import os
import re
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..resources import presets_dir
from . import keypath
from .design import ControlSpec, Design, DesignError, ObserverSpec, Weights, design
from .errors import FieldError, cut, shown
from .model import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES
from .params import AirframeParams, Motor, ParameterError, Parameters, Propeller

__all__ = [
    "PresetError",
    "PresetMeta",
    "Preset",
    "PresetStore",
    "load",
    "loads",
    "dumps",
    "now_stamp",
    "save",
    "list_presets",
    "builtin_root",
    "user_root",
    "default_store",
    "check_name",
    "MAX_FILE_BYTES",
]

MAX_FILE_BYTES = 256 * 1024  #: ours are ~1.5 KB
MAX_DEPTH = 3  #: table > section > array of numbers
MAX_ARRAY = 64  #: the longest array of a preset has 9 entries
MAX_TEXT = 2000  #: characters of a string (description)
MAX_INT = 10**15  #: |integers| beyond it cannot be a physical value here (and 10**400 is no float)

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_MODELLED = {"propeller.inertia": "thin-rod", "motor.rotor_inertia": "thin-ring"}
_SECTIONS = ("meta", "airframe", "propeller", "motor", "control", "observer")
_META_KEYS = ("name", "group", "author", "description", "created")
_CONTROL_KEYS = ("fs", "Q", "R", "u_max")
_OBSERVER_KEYS = ("process", "sensor", "form")


class PresetError(FieldError, ValueError):
    """A preset file or name is not acceptable: names the file, the field, the value and what was expected.

    The value came from a file (a 10 MB array, a 400-digit integer, a deep list): shown bounded,
    and so is the expected text (it may quote the file)."""

    _show = staticmethod(functools.partial(shown, most=9, noun=" entries", arrays=True))

    def __init__(self, path: str | os.PathLike | None, field: str, value: Any, expected: str):
        self.path = str(path) if path is not None else None
        super().__init__(field, value, expected)

    def _where(self) -> str:
        return f"{self.path}: " if self.path else ""

    def _expected_text(self) -> str:
        return cut(str(self.expected), 300)


def _check_values(data: dict, path: str | os.PathLike | None) -> None:
    """Bounds on every value of parsed TOML (module doc), walked without recursion."""
    stack: list[tuple[str, Any, int]] = [(k, v, 1) for k, v in data.items()]
    while stack:
        field, v, depth = stack.pop()
        if isinstance(v, dict):
            if depth >= MAX_DEPTH - 1:  # sections only
                raise PresetError(path, field, "<table>", "a number, a string or an array of numbers")
            stack.extend((f"{field}.{k}", x, depth + 1) for k, x in v.items())
        elif isinstance(v, list):
            if depth >= MAX_DEPTH:  # arrays of numbers only, as a section's value
                raise PresetError(path, field, "<nested array>", "a number (arrays are one level deep)")
            if len(v) > MAX_ARRAY:
                raise PresetError(path, field, v, f"an array of at most {MAX_ARRAY} entries")
            stack.extend((f"{field}[{i}]", x, depth + 1) for i, x in enumerate(v))
        elif isinstance(v, bool):
            continue
        elif isinstance(v, int):
            if abs(v) > MAX_INT:
                digits = "many" if abs(v).bit_length() > 10_000 else str(len(str(abs(v))))
                raise PresetError(
                    path, field, f"<{digits}-digit integer>", f"a number of magnitude <= {MAX_INT:.0e}"
                )
        elif isinstance(v, str):
            if len(v) > MAX_TEXT:
                raise PresetError(path, field, f"<{len(v)} characters>", f"at most {MAX_TEXT} characters")


def check_name(kind: str, value: Any) -> str:
    """A preset or group name: 1-64 of [A-Za-z0-9_.-], not starting with a dot (cannot leave the folder).

    Parameters
    ----------
    kind : str
        ``"name"`` or ``"group"``: which meta field is checked, for the error (``meta.name``).
    value : object
        The proposed name, e.g. ``"eagle-2018"`` or ``"eagle"``.

    Returns
    -------
    str
        `value` unchanged when acceptable (so it can be used inline).

    Raises
    ------
    PresetError
        (field, value, expected) if `value` is not a string, has characters outside
        A-Z a-z 0-9 _ . -, starts with another character, is longer than 64 or contains ``..``.
    """
    if not isinstance(value, str) or not _NAME.match(value) or ".." in value:
        raise PresetError(
            None,
            f"meta.{kind}",
            value,
            "1-64 characters of A-Z a-z 0-9 _ . - starting with a letter or digit",
        )
    return value


@dataclass(frozen=True)
class PresetMeta:
    """The ``[meta]`` section: name and group (`check_name`), author, description, created (ISO 8601 UTC)."""

    name: str = "untitled"
    group: str = "default"
    author: str = ""
    description: str = ""
    created: str = ""

    def __post_init__(self) -> None:
        check_name("name", self.name)
        check_name("group", self.group)
        for key in ("author", "description", "created"):
            if not isinstance(getattr(self, key), str):
                raise PresetError(None, f"meta.{key}", getattr(self, key), "a string")


@dataclass(frozen=True)
class Preset:
    """A named set of parameters, LQR weights and observer variances."""

    meta: PresetMeta = field(default_factory=PresetMeta)
    params: Parameters = field(default_factory=Parameters)
    control: ControlSpec = field(default_factory=ControlSpec)
    observer: ObserverSpec = field(default_factory=ObserverSpec)

    def design(self) -> Design:
        """The LQR and observer design of this preset (`core.design.design`).

        Returns
        -------
        Design
            Ad, Bd, Cd at Ts = 1/fs, the gain K (3, 9), the observer gain L (9, 6) and the poles,
            from this preset's parameters, control spec and observer spec.

        Raises
        ------
        DesignError
            (field, value, expected) if the design cannot be made: no stabilising DARE
            solution, not controllable or observable, or an unstable loop (`core.design.design`).
        """
        return design(self.params, self.control, self.observer)

    def with_meta(self, **changes: Any) -> Preset:
        """A copy with some metadata fields changed (``name="mine"``, ``group="lab"``).

        Parameters
        ----------
        **changes : str
            New values of `PresetMeta` fields: name, group, author, description, created.

        Returns
        -------
        Preset
            The copy; parameters, control and observer are shared (they are frozen).

        Raises
        ------
        PresetError
            (field, value, expected) if a name or group fails `check_name` or a field is not a
            string.
        TypeError
            If a keyword is not a field of `PresetMeta`.
        """
        return dataclasses.replace(self, meta=dataclasses.replace(self.meta, **changes))

    def get(self, key: str) -> Any:
        """The value at a key path (``motor.tau``, ``control.Q[0]``; core/keypath.py).

        Parameters
        ----------
        key : str
            A key path: ``"motor.tau"``, ``"airframe.mass"``, ``"control.fs"``,
            ``"control.Q[0]"``, ``"control.u_max"``, ``"observer.form"``.

        Returns
        -------
        float, int, str, numpy.ndarray or None
            A physical field as a float in its SI unit (``"motor.tau"``: 0.035 s,
            ``"airframe.mass"`` in kg), or None for a modelled inertia (``"propeller.inertia"``,
            ``"motor.rotor_inertia"`` left to the thin-rod / thin-ring model) and the int
            ``airframe.motors``; ``control.fs`` in Hz; one vector entry as a float
            (``"control.Q[0]"``); a whole vector as a new float array (``"control.Q"``: (9,),
            ``"control.u_max"``: (3,) fractions of full throttle; ``"observer.sensor"``: (6,)
            variances in rad^2 and (rad/s)^2); ``observer.form`` as ``"predictor"`` or
            ``"current"``.

        Raises
        ------
        ParameterError
            (field, value, expected) if `key` is not a key path (`core.keypath.parse_key`) or
            names no field of its physical section.
        """
        section, name, i = keypath.parse_key(key)
        if section in keypath.PHYSICAL_SECTIONS:
            sub = getattr(self.params, section)
            if name not in {f.name for f in dataclasses.fields(sub)}:
                names = ", ".join(sorted(f.name for f in dataclasses.fields(sub)))
                raise ParameterError(key, None, f"one of {section}.{{{names}}}")
            v = getattr(sub, name)
            return v if v is None or name == "motors" else float(v)  # None: a modelled inertia
        v = _vectors(self, section)[name]
        if i is not None:
            return float(v[i])
        return np.array(v, dtype=float) if isinstance(v, np.ndarray) else v

    def with_value(self, key: str, value: Any) -> Preset:
        """A copy with one key path changed, validated (ParameterError / DesignError; core/keypath.py).

        Parameters
        ----------
        key : str
            A key path: ``"motor.tau"``, ``"control.fs"``, ``"control.Q[0]"``, ``"control.R"``
            (a whole vector), ``"observer.form"``.
        value : object
            The new value in the field's unit (``motor.tau`` in s, ``control.fs`` in Hz,
            ``control.u_max`` in fractions of full throttle); for a whole vector one number or a
            sequence of its length.

        Returns
        -------
        Preset
            The copy (this preset is unchanged), metadata kept.

        Raises
        ------
        ParameterError
            (field, value, expected) if `key` is not a key path, a physical field is unknown or
            out of its range, or a vector value is not a number or has the wrong length.
        DesignError
            (field, value, expected) if the control or observer section refuses the value (e.g.
            ``control.fs`` outside [1, 10000] Hz, a negative weight, an unknown ``observer.form``).
        """
        section, name, i = keypath.parse_key(key, value)
        if section in keypath.PHYSICAL_SECTIONS:
            return dataclasses.replace(self, params=self.params.replace(key, value))
        cur = dict(_vectors(self, section))
        if name in keypath.VECTORS[section]:
            vec = np.array(cur[name], dtype=float)
            if i is not None:
                vec[i] = _number(key, value)
            else:
                vec = _whole(key, value, vec.size)
            cur[name] = vec
        else:
            cur[name] = value
        if section == "control":
            spec = ControlSpec(fs=cur["fs"], weights=Weights(cur["Q"], cur["R"]), u_max=cur["u_max"])
            return dataclasses.replace(self, control=spec)
        ospec = ObserverSpec(process=cur["process"], sensor=cur["sensor"], form=cur["form"])
        return dataclasses.replace(self, observer=ospec)

    def same_meaning(self, other: Preset) -> bool:
        """Equal parameters, weights and observer (numbers compared exactly) and metadata.

        Parameters
        ----------
        other : Preset
            The preset to compare with (e.g. one loaded back from the file this one was saved to).

        Returns
        -------
        bool
            True if both would be written as the same file by `dumps`: every number equal
            (no tolerance), the same modelled inertias and the same metadata. (``==`` on presets
            raises ValueError: their numpy arrays compare element-wise.)
        """
        return _as_data(self) == _as_data(other)


def _vectors(preset: Preset, section: str) -> dict[str, Any]:
    """The control or observer section's values by key-path name."""
    if section == "control":
        c = preset.control
        return {"Q": c.weights.Q, "R": c.weights.R, "u_max": c.u_max, "fs": c.fs}
    o = preset.observer
    return {"process": o.process, "sensor": o.sensor, "form": o.form}


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(key, value, "a number")
    return float(value)


def _whole(key: str, value: Any, n: int) -> np.ndarray:
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return np.full(n, float(value))
    try:
        arr = np.array([_number(key, v) for v in value], dtype=float)
    except TypeError:
        raise ParameterError(key, value, f"a number or {n} numbers") from None
    if arr.size != n:
        raise ParameterError(key, value, f"1 or {n} numbers, got {arr.size}")
    return arr


# -- reading ----------------------------------------------------------------------------------


def _section(data: dict, name: str, allowed: tuple[str, ...], path: str | os.PathLike | None) -> dict:
    sec = data.get(name, {})
    if not isinstance(sec, dict):
        raise PresetError(path, name, f"<{type(sec).__name__}>", "a [section] table")
    for key in sec:
        if key not in allowed:
            raise PresetError(  # the value is not echoed: it may come from a file that is not a preset
                path,
                f"{name}.{cut(key, 40)}",
                "...",
                f"one of {name}.{{{', '.join(allowed)}}} (unknown key)",
            )
    return sec


def _from_data(data: dict, path: str | os.PathLike | None = None) -> Preset:
    for key in data:
        if key not in _SECTIONS:
            raise PresetError(  # never echo the value: a symlinked secret would be printed
                path, cut(key, 40), "...", f"one of the sections {', '.join(_SECTIONS)} (unknown section)"
            )
    _check_values(data, path)
    meta = _section(data, "meta", _META_KEYS, path)
    phys: dict[str, dict] = {}
    for sec in ("airframe", "propeller", "motor"):
        nominal = Parameters()
        kind: AirframeParams | Propeller | Motor = (
            nominal.airframe
            if sec == "airframe"
            else nominal.propeller
            if sec == "propeller"
            else nominal.motor
        )
        names = tuple(f.name for f in dataclasses.fields(kind))
        values = dict(_section(data, sec, names, path))
        for dotted, word in _MODELLED.items():
            s, _, k = dotted.partition(".")
            if s == sec and k in values:
                if values[k] == word:
                    values[k] = None
                elif isinstance(values[k], str):
                    raise PresetError(path, dotted, values[k], f'a number in kg m^2 or "{word}"')
        phys[sec] = values
    control = _section(data, "control", _CONTROL_KEYS, path)
    observer = _section(data, "observer", _OBSERVER_KEYS, path)
    try:
        if "created" in meta and isinstance(meta["created"], (_dt.datetime, _dt.date)):
            meta = {**meta, "created": meta["created"].isoformat()}
        pmeta = PresetMeta(**meta)
        params = Parameters.from_dict(phys)
        defaults = ControlSpec()
        weights = Weights(control.get("Q", defaults.weights.Q), control.get("R", defaults.weights.R))
        cspec = ControlSpec(
            fs=control.get("fs", defaults.fs), weights=weights, u_max=control.get("u_max", defaults.u_max)
        )
        ospec = ObserverSpec(**observer)
    except (ParameterError, DesignError, PresetError) as e:
        raise PresetError(path, e.field, e.value, e.expected) from None
    except (TypeError, ValueError, OverflowError, RecursionError) as e:
        # a wrong type that the dataclasses did not catch by name
        raise PresetError(
            path, "preset", "...", f"well-typed values ({type(e).__name__}: {cut(str(e), 120)})"
        ) from None
    return Preset(meta=pmeta, params=params, control=cspec, observer=ospec)


def loads(text: str, *, path: str | os.PathLike | None = None) -> Preset:
    """Parse preset TOML text; `path` only names the source in errors.

    Parameters
    ----------
    text : str
        The TOML text (module doc: sections, SI units, ``"thin-rod"`` / ``"thin-ring"``),
        at most `MAX_FILE_BYTES` characters; missing sections and keys take the defaults.
    path : str or os.PathLike, optional
        The file the text came from, named in the errors; never opened.

    Returns
    -------
    Preset
        The preset, validated by `core.params` and `core.design`'s specs.

    Raises
    ------
    PresetError
        (file, field, value, expected) for text that is too long, not TOML, beyond the bounds of
        the module doc, has an unknown section or key, or a value the core refuses. Never
        anything else.
    """
    if len(text) > MAX_FILE_BYTES:
        raise PresetError(
            path, "file", f"<{len(text)} characters>", f"a preset of at most {MAX_FILE_BYTES} bytes"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PresetError(path, "toml", cut(str(e), 120), "valid TOML") from None
    except RecursionError:
        raise PresetError(
            path, "toml", "<nested too deep>", "valid TOML arrays nested one level deep"
        ) from None
    return _from_data(data, path)


# -- writing ----------------------------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # shortest round-trip form, valid TOML for finite floats
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON strings are TOML basic strings
    if isinstance(v, (list, tuple, np.ndarray)):
        return (
            "[" + ", ".join(_toml_value(float(x) if isinstance(x, np.floating) else x) for x in list(v)) + "]"
        )
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _as_data(p: Preset) -> dict:
    phys = p.params.as_dict()
    for dotted, word in _MODELLED.items():
        s, _, k = dotted.partition(".")
        if phys[s][k] is None:
            phys[s][k] = word
    return {
        "meta": dataclasses.asdict(p.meta),
        **phys,
        "control": {
            "fs": p.control.fs,
            "Q": [float(x) for x in p.control.weights.Q],
            "R": [float(x) for x in p.control.weights.R],
            "u_max": [float(x) for x in p.control.u_max],
        },
        "observer": {
            "process": [float(x) for x in p.observer.process],
            "sensor": [float(x) for x in p.observer.sensor],
            "form": p.observer.form,
        },
    }


#: The unit a preset file writes after each value: the physical sections' from core/params.py's
#: metadata (dimensionless ones get none), the control and observer entries' stated here.
_UNITS: dict[str, dict[str, str]] = {
    section: {
        f.name: f.metadata["unit"] for f in dataclasses.fields(kind) if f.metadata.get("unit", "-") != "-"
    }
    for section, kind in (("airframe", AirframeParams), ("propeller", Propeller), ("motor", Motor))
} | {
    "control": {
        "fs": "Hz",
        "Q": "on " + " ".join(STATE_NAMES),
        "R": "on " + " ".join(INPUT_NAMES),
        "u_max": "fraction of full throttle",
    },
    "observer": {
        "process": f"variances on {' '.join(INPUT_NAMES)} (through G = Bd)",
        "sensor": "variances on " + " ".join(OUTPUT_NAMES),
        "form": "predictor | current",
    },
}


def now_stamp() -> str:
    """Now as a preset's ``meta.created`` writes it: ISO 8601 UTC to the second.

    Returns
    -------
    str
        E.g. ``2026-12-15T14:56:54Z``.
    """
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def dumps(p: Preset) -> str:
    """The preset as TOML text, with units as comments.

    Parameters
    ----------
    p : Preset
        The preset to write.

    Returns
    -------
    str
        TOML with the sections ``[meta]``, ``[airframe]``, ``[propeller]``, ``[motor]``,
        ``[control]`` and ``[observer]``, each value followed by its unit (``tau = 0.035  # s``);
        floats in their shortest round-trip form, so ``loads(dumps(p))`` has the same meaning
        as `p` (`Preset.same_meaning`).
    """
    lines = []
    for sec, values in _as_data(p).items():
        lines.append(f"[{sec}]")
        for k, v in values.items():
            unit = _UNITS.get(sec, {}).get(k)
            lines.append(f"{k} = {_toml_value(v)}" + (f"  # {unit}" if unit else ""))
        lines.append("")
    return "\n".join(lines)


# -- where presets live -----------------------------------------------------------------------


def builtin_root() -> Path:
    """The shipped presets: the repository's presets/ in a checkout, the packaged copy when installed.

    Returns
    -------
    pathlib.Path
        The folder holding ``<group>/<name>.toml`` (e.g. ``eagle/eagle-2018.toml``); read only.
    """
    return presets_dir()


def user_root() -> Path:
    """Where presets are saved: $EAGLE_TUNER_PRESETS, else ~/.local/share/eagle_tuner/presets.

    Returns
    -------
    pathlib.Path
        $EAGLE_TUNER_PRESETS if set, else ``$XDG_DATA_HOME/eagle_tuner/presets`` (XDG_DATA_HOME
        defaulting to ~/.local/share). Not created here: `PresetStore.save` creates it.
    """
    env = os.environ.get("EAGLE_TUNER_PRESETS")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "eagle_tuner" / "presets"


@dataclass(frozen=True)
class PresetEntry:
    """One preset file found by a `PresetStore`: its group and name, its path, and if it is shipped."""

    group: str
    name: str
    path: Path
    builtin: bool


class PresetStore:
    """Presets found under a writable root (saved ones) and read-only roots (shipped ones).

    Parameters
    ----------
    root : pathlib.Path or str, optional
        The writable folder, ``<root>/<group>/<name>.toml``; `user_root` if None.
    readonly : tuple of pathlib.Path or str, optional
        Folders of shipped presets, searched after `root`; ``(builtin_root(),)`` if None.
    """

    def __init__(self, root: Path | str | None = None, readonly: tuple[Path | str, ...] | None = None):
        self.root = Path(root) if root is not None else user_root()
        self.readonly = tuple(Path(r) for r in (readonly if readonly is not None else (builtin_root(),)))

    def entries(self) -> list[PresetEntry]:
        """Every preset of the store, one entry per group/name.

        Returns
        -------
        list of PresetEntry
            Sorted by group, then name. A saved preset hides a shipped one of the same
            group/name (`root` is searched first); folders that do not exist are skipped.
        """
        seen: dict[tuple[str, str], PresetEntry] = {}
        for root, builtin in [(self.root, False)] + [(r, True) for r in self.readonly]:
            if not root.is_dir():
                continue
            for path in sorted(root.glob("*/*.toml")):
                key = (path.parent.name, path.stem)
                seen.setdefault(key, PresetEntry(key[0], key[1], path, builtin))
        return sorted(seen.values(), key=lambda e: (e.group, e.name))

    def find(self, ref: str) -> Path:
        """A preset by "name", "group/name" or a path to a .toml file.

        Parameters
        ----------
        ref : str
            ``"eagle-2018"`` (unique across groups), ``"eagle/eagle-2018"``, or a path ending in
            ``.toml`` (or containing a path separator and existing).

        Returns
        -------
        pathlib.Path
            The file (not read here).

        Raises
        ------
        PresetError
            (field, value, expected) if `ref` is empty or not a string, a given path is not a
            file, no preset has that name (the known ones are listed), or a bare name is in
            several groups.
        """
        if not isinstance(ref, str) or not ref:
            raise PresetError(None, "preset", ref, "a preset name, group/name or a path to a .toml file")
        p = Path(ref)
        if ref.endswith(".toml") or os.sep in ref and p.exists():
            if not p.is_file():
                raise PresetError(ref, "preset", ref, "an existing .toml file")
            return p
        group, _, name = ref.rpartition("/")
        matches = [e for e in self.entries() if e.name == name and (not group or e.group == group)]
        if not matches:
            known = ", ".join(f"{e.group}/{e.name}" for e in self.entries()) or "none"
            raise PresetError(None, "preset", ref, f"one of the known presets ({known})")
        if len(matches) > 1:
            raise PresetError(
                None,
                "preset",
                ref,
                "a group/name, since several groups have it: "
                + ", ".join(f"{e.group}/{e.name}" for e in matches),
            )
        return matches[0].path

    def _inside_a_root(self, path: Path) -> bool:
        real = path.resolve()
        return any(real.is_relative_to(r.resolve()) for r in (self.root, *self.readonly) if r.is_dir())

    def load(self, ref: str) -> Preset:
        """Find (`find`) and read a preset, bounded to `MAX_FILE_BYTES`.

        Parameters
        ----------
        ref : str
            ``"eagle-2018"``, ``"eagle/eagle-2018"`` or a path to a .toml file.

        Returns
        -------
        Preset
            The preset, validated (`loads`).

        Raises
        ------
        PresetError
            (file, field, value, expected) if `ref` finds no preset, a preset found by name is a
            symlink out of the store's folders, the file is over `MAX_FILE_BYTES`, unreadable or
            not UTF-8, or its content is refused (`loads`).
        """
        path = self.find(ref)
        explicit = ref.endswith(".toml") or os.sep in ref and Path(ref).exists()
        if not explicit and not self._inside_a_root(path):
            # A group folder or preset that is a symlink out of the presets folder: not followed,
            # and its target is neither named nor read.
            raise PresetError(path, "file", "<symlink>", "a preset file inside the presets folder")
        try:
            with open(path, "rb") as f:
                raw = f.read(MAX_FILE_BYTES + 1)  # never more than the bound into memory
            if len(raw) > MAX_FILE_BYTES:
                raise PresetError(
                    path,
                    "file",
                    f"<over {MAX_FILE_BYTES} bytes>",
                    f"a preset of at most {MAX_FILE_BYTES} bytes",
                )
            text = raw.decode("utf-8")
        except (OSError, UnicodeDecodeError) as e:
            why = e.strerror if isinstance(e, OSError) else "not UTF-8"
            raise PresetError(path, "file", "...", f"a readable UTF-8 file ({why})") from None
        return loads(text, path=path)

    def path_of(self, group: str, name: str) -> Path:
        """Where `save` writes the preset `group`/`name` (the file may not exist yet).

        Parameters
        ----------
        group, name : str
            The preset's ``meta.group`` and ``meta.name`` (checked by `check_name`).

        Returns
        -------
        pathlib.Path
            ``root/<group>/<name>.toml``.

        Raises
        ------
        PresetError
            If the group or the name is not a valid preset name.
        """
        group, name = check_name("group", group), check_name("name", name)
        return self.root / group / f"{name}.toml"

    def save(self, preset: Preset, *, overwrite: bool = False) -> Path:
        """Write `preset` to root/<group>/<name>.toml atomically; refuses to overwrite unless asked.

        Parameters
        ----------
        preset : Preset
            The preset; its ``meta.group`` and ``meta.name`` give the file. An empty
            ``meta.created`` is set to now (UTC, ISO 8601, e.g. ``2026-12-15T14:56:54Z``).
        overwrite : bool, optional
            Replace an existing file of that group/name (default False: refuse).

        Returns
        -------
        pathlib.Path
            The file written (temporary file in the same folder, fsync, then rename).

        Raises
        ------
        PresetError
            (file, field, value, expected) if the name or group fails `check_name`, the group
            folder resolves outside `root` (a symlink), or the file exists and not `overwrite`.
        OSError
            If the folder cannot be created or written; no partial file is left.
        """
        target = self.path_of(preset.meta.group, preset.meta.name)
        folder, group, name = target.parent, preset.meta.group, preset.meta.name
        # Names are checked above; resolving as well guards against a symlinked group folder.
        folder.mkdir(parents=True, exist_ok=True)
        if self.root.resolve() not in target.resolve().parents:
            raise PresetError(target, "meta.group", group, "a folder inside the presets folder")
        if target.exists() and not overwrite:
            raise PresetError(target, "meta.name", name, "a name not used yet in this group (or overwrite)")
        if not preset.meta.created:
            preset = preset.with_meta(created=now_stamp())
        text = dumps(preset)
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return target


def default_store() -> PresetStore:
    """The store `load`, `save` and `list_presets` use when given none.

    Returns
    -------
    PresetStore
        Saved presets under `user_root` (read at each call, so $EAGLE_TUNER_PRESETS set later
        counts), then the shipped ones under `builtin_root`.
    """
    return PresetStore()


def load(ref: str, store: PresetStore | None = None) -> Preset:
    """Load a preset by name ("eagle-2018"), "group/name" or path.

    Parameters
    ----------
    ref : str
        ``"eagle-2018"``, ``"eagle/eagle-2018"`` or a path to a .toml file.
    store : PresetStore, optional
        Where names are looked up; `default_store` if None.

    Returns
    -------
    Preset
        The preset, validated (`PresetStore.load`).

    Raises
    ------
    PresetError
        (file, field, value, expected) if no such preset is found or the file is refused.
    """
    return (store or default_store()).load(ref)


def save(preset: Preset, store: PresetStore | None = None, *, overwrite: bool = False) -> Path:
    """Save a preset as ``<group>/<name>.toml`` in a store (`PresetStore.save`).

    Parameters
    ----------
    preset : Preset
        The preset; ``meta.group`` and ``meta.name`` give the file.
    store : PresetStore, optional
        Where to write; `default_store` (under `user_root`) if None.
    overwrite : bool, optional
        Replace an existing file of that group/name (default False: refuse).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    PresetError
        (file, field, value, expected) on a bad name or group, or an existing file without
        `overwrite`.
    OSError
        If the folder cannot be created or written.
    """
    return (store or default_store()).save(preset, overwrite=overwrite)


def list_presets(store: PresetStore | None = None) -> list[PresetEntry]:
    """The presets of a store (`PresetStore.entries`).

    Parameters
    ----------
    store : PresetStore, optional
        The store to list; `default_store` if None.

    Returns
    -------
    list of PresetEntry
        Sorted by group, then name; a saved preset hides a shipped one of the same group/name.
    """
    return (store or default_store()).entries()
