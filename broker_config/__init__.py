"""Zenoh configuration files of zenswarm (JSON5, minimal overrides of zenoh's defaults).

`path(name)` gives the file's location through `importlib.resources`, so it works from a wheel
too; `lease_ms()` the link lease that the environment sets over both files. This module does not
import zenoh: only `zenswarm.bus` does.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

NAMES = ("router.json5", "client.json5")

LEASE_ENV = "ZENSWARM_LEASE"
"""Environment variable: the link lease in seconds of every zenoh session a process opens (zenoh's
`transport.link.tx.lease`: a link that carries nothing, keep-alives included, for that long is
closed). Unset: zenoh's 10 s. `zenswarm launch --lease` sets it for the processes it starts."""
LEASE_RANGE_S = (1.0, 3600.0)


def lease_ms(environ: Mapping[str, str] = os.environ) -> int | None:
    """The lease `LEASE_ENV` asks for, in ms, or None when it is unset; ValueError (naming the
    variable) when it is not a number of seconds in `LEASE_RANGE_S`."""
    raw = environ.get(LEASE_ENV, "").strip()
    if not raw:
        return None
    lo, hi = LEASE_RANGE_S
    try:
        seconds = float(raw)
    except ValueError:
        seconds = math.nan
    if not (math.isfinite(seconds) and lo <= seconds <= hi):
        raise ValueError(f"{LEASE_ENV}={raw!r}: must be a number of seconds in [{lo:g}, {hi:g}]")
    return round(seconds * 1000)


def path(name: str) -> Path:
    """The filesystem path of the config `name` (one of `NAMES`)."""
    if name not in NAMES:
        raise ValueError(f"unknown broker config {name!r}; expected one of {', '.join(NAMES)}")
    return Path(str(resources.files(__name__).joinpath(name)))
