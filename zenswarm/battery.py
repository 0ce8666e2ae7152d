"""Seeded generator of multi-swarm encounter batteries, in the scenario TOML format.

An *encounter* is 2–6 swarms of 3–10 UAVs converging on one common region from random bearings
(pairwise at least 30° apart), each crossing the region and ending on its far side. Geometry, per
swarm `s` (frame and units as in `zenswarm.model`: metres, z up):

* bearing `β_s` of the start side, seen from the region centre; the bearings are drawn uniformly
  among all sets with circular gaps ≥ `min_bearing_sep_deg` (random rotation + Dirichlet gaps);
* aim point `a_s`: uniform in a horizontal disc of radius `aim_radius_m` around the centre, at the
  swarm's altitude offset `z_s ~ U(±altitude_offset_m)`;
* start: the formation centroid at `a_s + (R + v0·Δt_s)·(cos β_s, sin β_s, 0)`, where
  `R ~ U(start_distance_m)` is common to the scene and `Δt_s ~ U(±timing_offset_s)` shifts the
  swarm's arrival at the region;
* target (the swarm's end point): `a_s − R·(cos β_s, sin β_s, 0)`, i.e. straight through the region and
  `R` beyond it; level flight at `z_s`;
* initial velocity `v0` toward `a_s` (horizontal), the same for every member;
* formation: the `n_s` points of a staggered 3D lattice (horizontal spacing `spacing_m`, layers
  `layer_m` apart, alternate layers shifted by half a cell) nearest to a randomly stretched centre,
  rotated by a random yaw and jittered by ±`jitter_m` per axis; re-drawn until every intra-swarm
  spacing is ≥ d0;
* UAV type per swarm: random (fixed_wing / quadrotor) or fixed by `uav_type`.

A scene is re-drawn as a whole (same generator stream) until every inter-swarm distance at t = 0 is
≥ `min_initial_distance_m`. `t_max` = longest route / v0 + `t_margin_s`, rounded up to 10 s.

Reproducibility: scene `index` of a battery with seed `S` uses the integer seed
`scene_seed(S, index)` (NumPy `SeedSequence(S, spawn_key=(index,))`), written to the file's `seed`
and `description`; `generate_encounter(np.random.default_rng(seed), config, ...)` regenerates it.
The generator is pure (no I/O except `write_battery`), so CMA-ES training can draw scenes in memory.
Degraded communication is not part of the scenario format yet, so it is not generated.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from zenswarm.scenario import Scenario, parse_scenario

F64 = NDArray[np.float64]
TypeChoice = Literal["random", "fixed_wing", "quadrotor"]
UAV_TYPES: tuple[str, str] = ("fixed_wing", "quadrotor")
_LABELS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
_MAX_ATTEMPTS = 1000


@dataclass(frozen=True, slots=True)
class EncounterConfig:
    """Ranges the generator draws from (inclusive). Distances in m, times in s, angles in degrees."""

    n_swarms: tuple[int, int] = (2, 6)
    n_uavs: tuple[int, int] = (3, 10)
    min_bearing_sep_deg: float = 30.0
    start_distance_m: tuple[float, float] = (400.0, 600.0)
    timing_offset_s: float = 10.0
    altitude_offset_m: float = 15.0
    aim_radius_m: float = 20.0
    spacing_m: float = 20.0
    layer_m: float = 10.0
    jitter_m: float = 2.0
    uav_type: TypeChoice = "random"
    v0: float = 5.0
    d0: float = 15.0
    dt: float = 0.1
    t_margin_s: float = 60.0
    min_initial_distance_m: float = 100.0
    params: dict[str, Any] = field(default_factory=dict)
    """Extra `[params]` overrides written into every scene (docs/spec/model.md §7 keys)."""

    def __post_init__(self) -> None:
        lo, hi = self.n_swarms
        if not 1 <= lo <= hi <= len(_LABELS):
            raise ValueError(f"n_swarms must satisfy 1 <= min <= max <= {len(_LABELS)}, got {self.n_swarms}")
        if not 1 <= self.n_uavs[0] <= self.n_uavs[1]:
            raise ValueError(f"n_uavs must satisfy 1 <= min <= max, got {self.n_uavs}")
        if hi * self.min_bearing_sep_deg > 360.0:
            raise ValueError(f"{hi} swarms cannot be {self.min_bearing_sep_deg}° apart on a circle")
        if not 0 < self.start_distance_m[0] <= self.start_distance_m[1]:
            raise ValueError(f"start_distance_m must satisfy 0 < min <= max, got {self.start_distance_m}")
        for key in ("v0", "d0", "dt", "spacing_m", "layer_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key} must be > 0")
        s, lay = self.spacing_m, self.layer_m
        if min(s, math.sqrt(s * s / 2 + lay * lay), 2 * lay) < self.d0:
            raise ValueError(f"the lattice (spacing_m {s}, layer_m {lay}) is closer than d0 = {self.d0} m")
        for key in ("timing_offset_s", "altitude_offset_m", "aim_radius_m", "jitter_m", "t_margin_s"):
            if getattr(self, key) < 0:
                raise ValueError(f"{key} must be >= 0")
        if self.uav_type not in ("random", *UAV_TYPES):
            raise ValueError(f"uav_type must be random, fixed_wing or quadrotor, got {self.uav_type!r}")


@dataclass(frozen=True, slots=True)
class SwarmPlan:
    """One generated swarm: what was drawn, and the resulting initial state."""

    label: str
    uav_type: str
    bearing_deg: float
    altitude_offset_m: float
    timing_offset_s: float
    aim: tuple[float, float, float]
    target: tuple[float, float, float]
    velocity: tuple[float, float, float]
    positions: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True, slots=True)
class Encounter:
    """A generated scene: its TOML text, the validated `Scenario` and the drawn geometry."""

    name: str
    seed: int | None
    toml: str
    scenario: Scenario
    swarms: tuple[SwarmPlan, ...]
    start_distance_m: float
    t_max: float
    min_initial_inter_distance_m: float
    nominal_min_centroid_distance_m: float
    """Closest approach of two swarm centroids if every swarm flew straight on (a conflict measure)."""


def scene_seed(battery_seed: int, index: int) -> int:
    """The integer seed of scene `index` of a battery (fits in a TOML integer)."""
    ss = np.random.SeedSequence(battery_seed, spawn_key=(index,))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def generate_battery(count: int, seed: int, config: EncounterConfig | None = None) -> list[Encounter]:
    """`count` encounters; scene i is drawn from `default_rng(scene_seed(seed, i))`."""
    cfg = config or EncounterConfig()
    out = []
    for index in range(count):
        s = scene_seed(seed, index)
        name = f"enc-s{seed}-{index:04d}"
        note = f"battery seed {seed}, scene {index}"
        out.append(generate_encounter(np.random.default_rng(s), cfg, name=name, seed=s, note=note))
    return out


def write_battery(encounters: list[Encounter], out_dir: str | Path) -> list[Path]:
    """Write each encounter to `out_dir/<name>.toml` (overwriting); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for enc in encounters:
        path = out / f"{enc.name}.toml"
        path.write_text(enc.toml, encoding="utf-8")
        paths.append(path)
    return paths


def generate_encounter(
    rng: np.random.Generator,
    config: EncounterConfig | None = None,
    *,
    name: str = "encounter",
    seed: int | None = None,
    note: str = "",
) -> Encounter:
    """Draw one encounter from `rng` (see the module docstring for the geometry).

    `seed` is only recorded (file `seed` and description); the draws come from `rng`.
    Raises ValueError if no valid scene is found in 1000 attempts (an infeasible config).
    """
    cfg = config or EncounterConfig()
    for _ in range(_MAX_ATTEMPTS):
        drawn = _draw(rng, cfg)
        if drawn is not None:
            plans, radius = drawn
            return _build(plans, radius, cfg, name=name, seed=seed, note=note)
    raise ValueError(
        f"no encounter with initial inter-swarm distance >= {cfg.min_initial_distance_m} m found"
    )


# --- drawing ------------------------------------------------------------------------------------


def _bearings(rng: np.random.Generator, n: int, min_sep_deg: float) -> F64:
    """n bearings [deg] with circular gaps >= min_sep_deg, uniform over such sets, in random order."""
    if n == 1:
        return np.array([rng.uniform(0.0, 360.0)])
    free = 360.0 - n * min_sep_deg
    gaps = min_sep_deg + free * rng.dirichlet(np.ones(n))
    start = rng.uniform(0.0, 360.0)
    angles = (start + np.concatenate([[0.0], np.cumsum(gaps[:-1])])) % 360.0
    return np.asarray(rng.permutation(angles), dtype=np.float64)


def _lattice(radius: int) -> F64:
    """Staggered 3-layer lattice in cell units (x, y horizontal; z = layer index −1, 0, 1)."""
    pts = []
    for k in (-1, 0, 1):
        shift = 0.5 if k % 2 else 0.0
        for i in range(-radius, radius + 1):
            for j in range(-radius, radius + 1):
                pts.append((i + shift, j + shift, float(k)))
    return np.array(pts, dtype=np.float64)


def _formation(rng: np.random.Generator, n: int, cfg: EncounterConfig) -> F64:
    """n offsets [m] around the centroid: a jittered, randomly shaped and rotated compact lattice patch."""
    cells = _lattice(3)
    metric = np.array([cfg.spacing_m, cfg.spacing_m, cfg.layer_m])
    for _ in range(_MAX_ATTEMPTS):
        stretch = np.exp(rng.uniform(-0.4, 0.4, 3))  # random aspect: line-, slab- or ball-like patches
        centre = rng.uniform(-0.5, 0.5, 3) * np.array([1.0, 1.0, 0.6])
        score = np.sum(((cells - centre) * stretch) ** 2, axis=1) + rng.uniform(0.0, 0.3, len(cells))
        chosen = cells[np.argsort(score, kind="stable")[:n]] * metric
        yaw = rng.uniform(0.0, 2 * math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pts = chosen @ rot.T + rng.uniform(-cfg.jitter_m, cfg.jitter_m, (n, 3))
        pts -= pts.mean(axis=0)
        pts = np.round(pts, 3)
        if n == 1 or _min_pair_distance(pts) >= cfg.d0:
            return np.asarray(pts, dtype=np.float64)
    raise ValueError("cannot draw a formation with d0 spacing; increase spacing_m")


def _min_pair_distance(pts: F64, other: F64 | None = None) -> float:
    if other is None:
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        return float(d[np.triu_indices(len(pts), 1)].min())
    return float(np.linalg.norm(pts[:, None, :] - other[None, :, :], axis=2).min())


def _draw(rng: np.random.Generator, cfg: EncounterConfig) -> tuple[list[SwarmPlan], float] | None:
    """One attempt; None if the initial inter-swarm distance check fails."""
    n_swarms = int(rng.integers(cfg.n_swarms[0], cfg.n_swarms[1] + 1))
    radius = float(rng.uniform(*cfg.start_distance_m))
    bearings = _bearings(rng, n_swarms, cfg.min_bearing_sep_deg)
    plans = []
    for s in range(n_swarms):
        n = int(rng.integers(cfg.n_uavs[0], cfg.n_uavs[1] + 1))
        drawn_type = UAV_TYPES[int(rng.integers(0, 2))]
        uav_type = drawn_type if cfg.uav_type == "random" else cfg.uav_type
        z = float(rng.uniform(-cfg.altitude_offset_m, cfg.altitude_offset_m))
        dt_s = float(rng.uniform(-cfg.timing_offset_s, cfg.timing_offset_s))
        rho = cfg.aim_radius_m * math.sqrt(float(rng.uniform()))
        phi = float(rng.uniform(0.0, 2 * math.pi))
        aim = np.array([rho * math.cos(phi), rho * math.sin(phi), z])
        b = math.radians(float(bearings[s]))
        out = np.array([math.cos(b), math.sin(b), 0.0])
        start = aim + (radius + cfg.v0 * dt_s) * out
        target = aim - radius * out
        offsets = _formation(rng, n, cfg)
        positions = np.round(start + offsets, 3)
        velocity = -cfg.v0 * out + 0.0  # +0.0: no negative zeros in the file
        plans.append(
            SwarmPlan(
                label=_LABELS[s],
                uav_type=uav_type,
                bearing_deg=round(float(bearings[s]), 3),
                altitude_offset_m=round(z, 3),
                timing_offset_s=round(dt_s, 3),
                aim=_vec(np.round(aim, 3)),
                target=_vec(np.round(target, 3)),
                velocity=_vec(np.round(velocity, 9)),
                positions=tuple(_vec(p) for p in positions),
            )
        )
    if _min_inter_distance(plans) < cfg.min_initial_distance_m:
        return None
    return plans, radius


def _vec(a: F64) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _min_inter_distance(plans: list[SwarmPlan]) -> float:
    best = math.inf
    for a in range(len(plans)):
        for b in range(a + 1, len(plans)):
            pa = np.array(plans[a].positions)
            pb = np.array(plans[b].positions)
            best = min(best, _min_pair_distance(pa, pb))
    return best


def _nominal_min_centroid_distance(plans: list[SwarmPlan], horizon: float) -> float:
    """Min over pairs of swarms of the straight-line closest approach of their centroids in [0, horizon]."""
    best = math.inf
    for a in range(len(plans)):
        for b in range(a + 1, len(plans)):
            p = np.mean(plans[b].positions, axis=0) - np.mean(plans[a].positions, axis=0)
            v = np.array(plans[b].velocity) - np.array(plans[a].velocity)
            vv = float(v @ v)
            t = 0.0 if vv < 1e-12 else min(max(-float(p @ v) / vv, 0.0), horizon)
            best = min(best, float(np.linalg.norm(p + v * t)))
    return best


# --- TOML ----------------------------------------------------------------------------------------


def _f(x: float) -> str:
    """A float as TOML (always with a decimal point or exponent)."""
    text = repr(float(x))
    return text if ("." in text or "e" in text or "inf" in text or "nan" in text) else f"{text}.0"


def _v(vec: tuple[float, float, float]) -> str:
    return "[" + ", ".join(_f(c) for c in vec) + "]"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _f(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    raise ValueError(f"unsupported [params] value {value!r}")


def _build(
    plans: list[SwarmPlan], radius: float, cfg: EncounterConfig, *, name: str, seed: int | None, note: str
) -> Encounter:
    routes = [float(np.linalg.norm(np.array(pl.target) - np.mean(pl.positions, axis=0))) for pl in plans]
    t_max = math.ceil((max(routes) / cfg.v0 + cfg.t_margin_s) / 10.0) * 10.0
    min_init = _min_inter_distance(plans)
    nominal = _nominal_min_centroid_distance(plans, t_max)
    counts = "+".join(str(len(pl.positions)) for pl in plans)
    types = ",".join("FW" if pl.uav_type == "fixed_wing" else "Q" for pl in plans)
    desc = (
        f"generated encounter ({note + '; ' if note else ''}scene seed {seed}): {len(plans)} swarms of "
        f"{counts} UAVs ({types}), start radius {radius:.1f} m, bearings "
        + ",".join(f"{pl.bearing_deg:.0f}" for pl in plans)
        + " deg, altitude offsets "
        + ",".join(f"{pl.altitude_offset_m:+.1f}" for pl in plans)
        + " m, timing offsets "
        + ",".join(f"{pl.timing_offset_s:+.1f}" for pl in plans)
        + f" s; nominal closest centroid approach {nominal:.1f} m"
    )
    lines = [
        f"# {name}: generated by zenswarm.battery (seeded; regenerate with generate_encounter)",
        f"name = {json.dumps(name)}",
        f"description = {json.dumps(desc, ensure_ascii=False)}",
        f"dt = {_f(cfg.dt)}",
        f"t_max = {_f(t_max)}",
        f"d0 = {_f(cfg.d0)}",
    ]
    if seed is not None:
        lines.append(f"seed = {int(seed)}")
    params = dict(cfg.params)
    if cfg.v0 != 5.0:
        params.setdefault("v0", cfg.v0)
    if params:
        lines += ["", "[params]"] + [f"{k} = {_toml_value(v)}" for k, v in sorted(params.items())]
    uav_no = 0
    for pl in plans:
        lines += [
            "",
            "[[swarm]]",
            f'label = "{pl.label}"',
            f'uav_type = "{pl.uav_type}"',
            f"target = {_v(pl.target)}",
            f"# bearing {pl.bearing_deg} deg, altitude offset {pl.altitude_offset_m} m, "
            f"timing offset {pl.timing_offset_s} s, aim point {_v(pl.aim)}",
        ]
        for pos in pl.positions:
            uav_no += 1
            lines += ["", "[[swarm.uav]]", f'id = "uav{uav_no}"', f"position = {_v(pos)}"]
            lines.append(f"velocity = {_v(pl.velocity)}")
    text = "\n".join(lines) + "\n"
    scenario = parse_scenario(text, source=f"<generated {name}>")
    return Encounter(
        name=name,
        seed=seed,
        toml=text,
        scenario=scenario,
        swarms=tuple(plans),
        start_distance_m=round(radius, 3),
        t_max=t_max,
        min_initial_inter_distance_m=min_init,
        nominal_min_centroid_distance_m=nominal,
    )
