"""Seeded scenes for training and validation: single-swarm (docs/spec/model.md §4.3), multi-swarm encounters.

One function, `make_scenes(seed, n_single, n_multi)`, serves both: a generation's training scenes use
seed `base_seed + generation`; the validation set uses the fixed `VALIDATION_SEED`, which the
optimizer refuses to train on. Scene `i` of kind `k` (0 single, 1 multi) is drawn from
`default_rng(SeedSequence(seed, spawn_key=(k, i)))`, so a scene does not depend on how many others
are drawn with it.

* **single** (§4.3): one fixed-wing swarm, N ~ U{3..9}; positions uniform in a box of side
  L = 25·N^(1/3) m (z half as thick), rejection-sampled with spacing ≥ d0; goal at U(600, 1000) m,
  random azimuth, z = 0; speed v0, yaw = bearing to the goal + U(±45°), pitch U(±0.17 rad); 100 s.
* **multi**: `zenswarm.battery.generate_encounter` with `TRAINING_ENCOUNTERS` (2–3 fixed-wing swarms
  of 3–6 UAVs converging from 200–280 m; about 1.5× the agent-steps of a single-swarm scene).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from zenswarm.battery import EncounterConfig, generate_encounter
from zenswarm.params import Params
from zenswarm.scenario import Scenario, Uav

Kind = Literal["single", "multi"]
VALIDATION_SEED = 900_000_001
"""Seed of the fixed validation set; training seeds base_seed + g must never reach it."""
VALIDATION_SIZE = (50, 50)
"""(single, multi) scenes of the validation set."""
SINGLE_DURATION_S = 100.0

TRAINING_ENCOUNTERS = EncounterConfig(
    n_swarms=(2, 3),
    n_uavs=(3, 6),
    start_distance_m=(200.0, 280.0),
    timing_offset_s=8.0,
    altitude_offset_m=10.0,
    aim_radius_m=15.0,
    uav_type="fixed_wing",
    t_margin_s=30.0,
)


@dataclass(frozen=True, slots=True)
class Scene:
    """A seeded scene; `scenario.params` carries its run length (t_max), dt and d0."""

    kind: Kind
    index: int
    seed: int
    scenario: Scenario


def _rng(seed: int, kind: Kind, index: int) -> np.random.Generator:
    return np.random.default_rng(
        np.random.SeedSequence(seed, spawn_key=(0 if kind == "single" else 1, index))
    )


def single_swarm_scene(
    rng: np.random.Generator, *, name: str, seed: int | None = None, n_uavs: int | None = None
) -> Scenario:
    """One §4.3 training scene drawn from `rng` (fixed-wing, one swarm labelled 'A', 100 s).

    `n_uavs` fixes N (benchmarks); by default N ~ U{3..9} (drawn either way, so the stream is the same).
    """
    p = Params(t_max=SINGLE_DURATION_S)
    n = int(rng.integers(3, 10))
    n = n if n_uavs is None else n_uavs
    side = 25.0 * n ** (1.0 / 3.0)
    half = np.array([side / 2, side / 2, side / 4])
    while True:  # rejection sampling, restarted if the box jams
        pts: list[np.ndarray] = []
        for _ in range(20_000):
            c = rng.uniform(-half, half)
            if all(float(np.sqrt(((c - q) ** 2).sum())) >= p.d0 for q in pts):
                pts.append(c)
                if len(pts) == n:
                    break
        if len(pts) == n:
            break
    azimuth = rng.uniform(0.0, 2 * math.pi)
    dist = rng.uniform(600.0, 1000.0)
    goal = (dist * math.cos(azimuth), dist * math.sin(azimuth), 0.0)
    uavs = []
    for m, c in enumerate(pts):
        bearing = math.atan2(goal[1] - c[1], goal[0] - c[0])
        yaw = bearing + rng.uniform(-math.pi / 4, math.pi / 4)
        pitch = rng.uniform(-0.17, 0.17)
        vel = (
            p.v0 * math.cos(pitch) * math.cos(yaw),
            p.v0 * math.cos(pitch) * math.sin(yaw),
            p.v0 * math.sin(pitch),
        )
        uavs.append(Uav(f"uav{m + 1}", "A", "fixed_wing", goal, (float(c[0]), float(c[1]), float(c[2])), vel))
    return Scenario(name, f"single-swarm §4.3 scene, {n} UAVs, seed {seed}", p, tuple(uavs), seed)


def make_scene(seed: int, kind: Kind, index: int, n_uavs: int | None = None) -> Scene:
    """Scene `index` of `kind` for `seed` (independent of any other); `n_uavs` fixes a single-swarm N."""
    rng = _rng(seed, kind, index)
    name = f"{kind}-s{seed}-{index:03d}"
    if kind == "single":
        scenario = single_swarm_scene(rng, name=name, seed=seed, n_uavs=n_uavs)
    else:
        scenario = generate_encounter(rng, TRAINING_ENCOUNTERS, name=name, seed=seed).scenario
    return Scene(kind, index, seed, scenario)


def make_scenes(seed: int, n_single: int, n_multi: int, n_uavs: int | None = None) -> list[Scene]:
    """`n_single` single-swarm (of `n_uavs` UAVs if given) then `n_multi` multi-swarm scenes of `seed`."""
    out = [make_scene(seed, "single", i, n_uavs) for i in range(n_single)]
    return out + [make_scene(seed, "multi", i) for i in range(n_multi)]


def split_mix(m: int, mix: str) -> tuple[int, int]:
    """(n_single, n_multi) for `m` scenes: 'single', 'multi' or 'mixed' (half each; odd one single)."""
    if mix == "single":
        return m, 0
    if mix == "multi":
        return 0, m
    if mix == "mixed":
        return m - m // 2, m // 2
    raise ValueError(f"scene mix must be single, multi or mixed, got {mix!r}")


def validation_scenes(n_single: int = VALIDATION_SIZE[0], n_multi: int = VALIDATION_SIZE[1]) -> list[Scene]:
    """The fixed validation set (seed `VALIDATION_SEED`), never used for training."""
    return make_scenes(VALIDATION_SEED, n_single, n_multi)


def capped(scene: Scene, max_s: float) -> Scene:
    """`scene` with its run length cut to at most `max_s` seconds."""
    sc = scene.scenario
    if sc.params.t_max <= max_s:
        return scene
    p = sc.params.with_overrides({"t_max": max_s}, source=sc.name)
    return Scene(scene.kind, scene.index, scene.seed, sc.with_params(p))
