"""The zenoh key-expression layout of a run. Every key lives under its run id, so two runs on one
router never see each other's traffic; the sender's id is always the last chunk, so a router ACL
can later pin each key to the one principal allowed to publish it.

::

    zenswarm/v1/{run_id}/state/{cell}/{swarm}/{uav_id}   UavState, published by that UAV
    zenswarm/v1/{run_id}/clock/tick                   Tick, published by the clock
    zenswarm/v1/{run_id}/control/{role}/{sender_id}   Start/Stop/Joined/Left/Lost/Lagging
    zenswarm/v1/{run_id}/metrics/{sender_id}          Metrics, published by the recorder
    zenswarm/v1/{run_id}/stats/{uav_id}               UavStats (realtime health), published by that UAV
    zenswarm/v1/{run_id}/alive/{role}/{id}            liveliness tokens (membership)

`cell` is the airspace cell of the state's position (`zenswarm.cells`) under spatial interest, else
`NO_CELL`; it comes before the sender so that "this UAV, any cell" is one key expression
(`own_states`, for the ACL) and "any UAV in this cell" another (`cell_states`, for a subscriber).
`role` is one of `ROLES`. Chunks must be non-empty and free of the key-expression specials
(`/ * $ # ?`); `check_chunk` enforces that before anything is declared.
"""

from __future__ import annotations

import re
from typing import Final, Literal

PREFIX: Final = "zenswarm/v1"
Role = Literal["uav", "clock", "recorder", "launcher"]
ROLES: Final = ("uav", "clock", "recorder", "launcher")
_BAD = re.compile(r"[/*$#?\s]")


class KeyChunkError(ValueError):
    """A run id, swarm label or UAV id that cannot be a key chunk."""


def check_chunk(value: str, what: str) -> str:
    """`value` if it is a valid single key chunk; raises `KeyChunkError` naming `what` otherwise."""
    if not value or _BAD.search(value):
        raise KeyChunkError(
            f"{what} {value!r} cannot be a zenoh key chunk (empty, or has / * $ # ? or space)"
        )
    return value


def run_root(run_id: str) -> str:
    return f"{PREFIX}/{check_chunk(run_id, 'run id')}"


NO_CELL: Final = "any"
"""The cell chunk of a state published without spatial interest."""


def state(run_id: str, swarm: str, uav_id: str, cell: str = NO_CELL) -> str:
    return (
        f"{run_root(run_id)}/state/{check_chunk(cell, 'cell')}/{check_chunk(swarm, 'swarm label')}"
        f"/{check_chunk(uav_id, 'UAV id')}"
    )


def all_states(run_id: str) -> str:
    return f"{run_root(run_id)}/state/*/*/*"


def cell_states(run_id: str, cell: str) -> str:
    """Every state published under `cell`."""
    return f"{run_root(run_id)}/state/{check_chunk(cell, 'cell')}/*/*"


def own_states(run_id: str, swarm: str, uav_id: str) -> str:
    """Every state key of one UAV, whatever its cell (what its ACL lets it put on)."""
    return f"{run_root(run_id)}/state/*/{check_chunk(swarm, 'swarm label')}/{check_chunk(uav_id, 'UAV id')}"


CLOCK_ID: Final = "clock"
"""The sender id of the clock (owner of `clock/tick`)."""
RECORDER_ID: Final = "recorder"
"""The sender id of the recorder (owner of `metrics/recorder`)."""


def tick(run_id: str) -> str:
    return f"{run_root(run_id)}/clock/tick"


def control(run_id: str, role: Role, sender_id: str) -> str:
    return f"{run_root(run_id)}/control/{role}/{check_chunk(sender_id, 'sender id')}"


def all_control(run_id: str) -> str:
    return f"{run_root(run_id)}/control/*/*"


def metrics(run_id: str, sender_id: str = "recorder") -> str:
    return f"{run_root(run_id)}/metrics/{check_chunk(sender_id, 'sender id')}"


def all_metrics(run_id: str) -> str:
    return f"{run_root(run_id)}/metrics/*"


def stats(run_id: str, uav_id: str) -> str:
    return f"{run_root(run_id)}/stats/{check_chunk(uav_id, 'UAV id')}"


def all_stats(run_id: str) -> str:
    return f"{run_root(run_id)}/stats/*"


def control_prefix(run_id: str) -> str:
    """The key prefix of every run control message (`control(run_id, ...)`)."""
    return f"{run_root(run_id)}/control/"


def wake_prefixes(run_id: str) -> tuple[str, str]:
    """The key prefixes whose messages a lazy UAV subscriber must act on at once (the clock's
    ticks, run control); UAV states and metrics may wait for the next of those."""
    return f"{run_root(run_id)}/clock/", control_prefix(run_id)


def alive(run_id: str, role: Role, member_id: str) -> str:
    return f"{run_root(run_id)}/alive/{role}/{check_chunk(member_id, 'member id')}"


def all_alive(run_id: str, role: Role | None = None) -> str:
    return f"{run_root(run_id)}/alive/{role or '*'}/*"


def last_chunks(key: str, n: int) -> tuple[str, ...]:
    """The last `n` chunks of `key` (e.g. `(swarm, uav_id)` of a state key)."""
    parts = key.rsplit("/", n)
    return tuple(parts[-n:]) if len(parts) > n else ()


def kind(run_id: str, key: str) -> str | None:
    """The chunk after the run root ('state', 'clock', 'control', 'metrics', 'stats', 'alive'), or None
    if `key` does not belong to `run_id`."""
    root = run_root(run_id) + "/"
    if not key.startswith(root):
        return None
    return key[len(root) :].split("/", 1)[0]


def sender_of(key: str) -> str:
    """The id of the only principal allowed to publish on `key`: its last chunk, or the clock for
    `clock/tick` (a forged message is one whose `sender` differs from this)."""
    head, _, last = key.rpartition("/")
    if last == "tick" and head.endswith("/clock"):
        return CLOCK_ID
    return last
