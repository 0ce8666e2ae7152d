"""Zenoh configuration files of zenswarm (JSON5, minimal overrides of zenoh's defaults).

`path(name)` gives the file's location through `importlib.resources`, so it works from a wheel
too. This module does not import zenoh: only `zenswarm.bus` does.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

NAMES = ("router.json5", "client.json5")


def path(name: str) -> Path:
    """The filesystem path of the config `name` (one of `NAMES`)."""
    if name not in NAMES:
        raise ValueError(f"unknown broker config {name!r}; expected one of {', '.join(NAMES)}")
    return Path(str(resources.files(__name__).joinpath(name)))
