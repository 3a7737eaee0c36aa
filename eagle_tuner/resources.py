"""Where the shipped data lives: the repository's top-level folders in a checkout, or the copies a
non-editable install carries in eagle_tuner/_data/ (see pyproject.toml, force-include)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["data_dir", "presets_dir", "web_assets_dir"]

_PACKAGE = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    packaged = _PACKAGE / "_data" / name
    if packaged.is_dir():
        return packaged
    return _PACKAGE.parent / name


def presets_dir() -> Path:
    return data_dir("presets")


def web_assets_dir() -> Path:
    return data_dir("web_assets")
