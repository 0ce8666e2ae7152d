"""What defines an optimisation run: `RunConfig` (stored in the checkpoint, so a resume must not
change it), the parameters it starts from and its starting point x0."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from zenswarm.optimize.space import Space
from zenswarm.params import PAPER_METHOD, Params, merge_tables

PATIENCE = 20


@dataclass(frozen=True, slots=True)
class RunConfig:
    """Everything that defines a run (stored in the checkpoint; a resume must not change it)."""

    names: tuple[str, ...]
    base: dict[str, Any]
    """§7 overrides of the fixed parameters (from `--params START`); {} = published defaults."""
    x0: tuple[float, ...]
    sigma0: float = 0.3
    popsize: int = 8
    scenes: int = 12
    mix: str = "mixed"
    seed: int = 1
    start_source: str = "published"
    max_scene_s: float | None = None
    """Cap on each training scene's run length [s] (quick runs and tests); None = the scene's own."""
    n_uavs: int | None = None
    """Fixed N of the single-swarm training scenes (benchmarks); None = N ~ U{3..9} (§4.3)."""
    patience: int = PATIENCE
    """Stop after this many generations without improving the best J (§4.3: 20); 0 = never."""

    def space(self) -> Space:
        return Space(self.names, fixed_params(self.base, self.start_source))


def fixed_params(base: dict[str, Any], source: str) -> Params:
    """The parameters an optimisation starts from: `base` over the paper's method (the optimiser
    tunes the paper's method unless `base` names another rule)."""
    return Params().with_overrides(merge_tables(PAPER_METHOD, base), source=source)


def default_x0(space: Space, start: dict[str, Any] | None) -> tuple[float, ...]:
    """x0: 0.5 in every coordinate (§4.3), or the encoding of START's values where it sets them."""
    if not start:
        return tuple(0.5 for _ in space.names)
    x = space.encode(start)
    return tuple(float(x[i]) if n in start else 0.5 for i, n in enumerate(space.names))
