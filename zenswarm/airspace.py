"""Seeded generator of a large airspace (pure): M swarms of K UAVs on crossing routes over several km.

Geometry (metres, z up; every draw from one `numpy.random.Generator` seeded by `seed`):

* swarm s starts with its formation centroid at bearing β_s and distance R_s ~ U(`start_distance_m`)
  from the airspace centre; the bearings are the M equal sectors of the circle, each jittered
  within ±25 % of its sector, in random order; its altitude is z_s ~ U(±`altitude_offset_m`);
* its aim point a_s is uniform in a disc of radius `aim_radius_m` around the centre (at z_s), so
  the M straight routes cross each other at many points (not all at one);
* the target (the swarm's end point) is as far beyond a_s as the start is before it; every member
  starts at v0 toward a_s (level flight);
* the formation is the K points of a staggered 3-layer lattice (horizontal spacing `spacing_m`,
  layers `layer_m` apart, alternate layers shifted by half a cell) nearest to the centroid, under a
  random yaw;
* the airspace is re-drawn until every inter-swarm distance at t = 0 is ≥ `min_initial_distance_m`
  (the swarms are separated at start);
* `t_max` = the longest route / v0 + `t_margin_s`, rounded up to 10 s; `[comm] range` =
  `range_m` (the communication range spatial interest needs; None: no `[comm]` written) and
  `timeout` = `timeout_s`: a peer not heard for that long is forgotten, not held where it left
  range for ever (such ghosts blinded `vo` in the 1000-UAV crossing,
  docs/avoidance-study/dense-crossing.md); with 2·v0·timeout < range − D_safe2 a peer is
  forgotten before it could matter.

`generate_airspace` returns the scenario TOML text (validated by `zenswarm.scenario.parse_scenario`);
`zenswarm airspace` writes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from zenswarm.scenario import Scenario, parse_scenario

F64 = NDArray[np.float64]
_MAX_ATTEMPTS = 200


@dataclass(frozen=True, slots=True)
class AirspaceConfig:
    """What `generate_airspace` draws from (distances in m, times in s)."""

    swarms: int = 20
    per_swarm: int = 50
    start_distance_m: tuple[float, float] = (1500.0, 2200.0)
    aim_radius_m: float = 600.0
    altitude_offset_m: float = 20.0
    spacing_m: float = 25.0
    layer_m: float = 10.0
    v0: float = 5.0
    d0: float = 15.0
    dt: float = 0.1
    t_margin_s: float = 60.0
    min_initial_distance_m: float = 200.0
    range_m: float | None = 200.0
    timeout_s: float | None = 1.0
    uav_type: str = "fixed_wing"

    def __post_init__(self) -> None:
        if not 1 <= self.swarms <= 702:
            raise ValueError(f"swarms must be 1..702, got {self.swarms}")
        if not 1 <= self.per_swarm <= 10_000:
            raise ValueError(f"per_swarm must be 1..10000, got {self.per_swarm}")
        lo, hi = self.start_distance_m
        if not 0 < lo <= hi:
            raise ValueError(f"start_distance_m must satisfy 0 < min <= max, got {self.start_distance_m}")
        if min(self.spacing_m, math.hypot(self.spacing_m / math.sqrt(2), self.layer_m)) < self.d0:
            raise ValueError(
                f"the lattice (spacing {self.spacing_m}, layers {self.layer_m}) is closer than d0"
            )
        if self.uav_type not in ("fixed_wing", "quadrotor"):
            raise ValueError(f"uav_type must be fixed_wing or quadrotor, got {self.uav_type!r}")


def label(n: int) -> str:
    """Swarm labels A..Z, then AA, AB, ..."""
    letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
    return letters[n] if n < 26 else letters[n // 26 - 1] + letters[n % 26]


def formation(k: int, spacing: float, layer: float, yaw: float) -> F64:
    """The k offsets [m] of the staggered 3-layer lattice nearest to the centroid, rotated by `yaw`."""
    side = math.ceil(math.sqrt(k / 3)) + 2
    cells = [
        (i + (0.5 if z % 2 else 0.0), j + (0.5 if z % 2 else 0.0), float(z))
        for z in (-1, 0, 1)
        for i in range(-side, side + 1)
        for j in range(-side, side + 1)
    ]
    pts = np.array(cells, dtype=np.float64) * np.array([spacing, spacing, layer])
    order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0], np.round(np.sum(pts**2, axis=1), 6)))
    chosen = pts[order[:k]]
    c, s = math.cos(yaw), math.sin(yaw)
    rotated = chosen @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    return np.asarray(rotated - rotated.mean(axis=0), dtype=np.float64)


def _f(x: float, digits: int = 3) -> str:
    text = repr(float(round(x, digits)) + 0.0)
    return text if ("." in text or "e" in text) else f"{text}.0"


def _v(a: F64, digits: int = 3) -> str:
    return "[" + ", ".join(_f(float(c), digits) for c in a) + "]"


def _draw(rng: np.random.Generator, cfg: AirspaceConfig) -> list[tuple[F64, F64, F64]] | None:
    """One attempt: per swarm (positions (K, 3), velocity (3,), target (3,)); None if too close."""
    sector = 2 * math.pi / cfg.swarms
    bearings = [(n + rng.uniform(-0.25, 0.25)) * sector for n in rng.permutation(cfg.swarms)]
    out = []
    for beta in bearings:
        radius = float(rng.uniform(*cfg.start_distance_m))
        rho, phi = cfg.aim_radius_m * math.sqrt(float(rng.uniform())), float(rng.uniform(0, 2 * math.pi))
        z = float(rng.uniform(-cfg.altitude_offset_m, cfg.altitude_offset_m))
        aim = np.array([rho * math.cos(phi), rho * math.sin(phi), z])
        start = np.array([radius * math.cos(beta), radius * math.sin(beta), z])
        route = aim - start
        heading = route / np.linalg.norm(route)
        offsets = formation(cfg.per_swarm, cfg.spacing_m, cfg.layer_m, float(rng.uniform(0, 2 * math.pi)))
        out.append((np.round(start + offsets, 3), cfg.v0 * heading, np.round(aim + route, 3)))
    for a in range(len(out)):
        for b in range(a + 1, len(out)):
            d = np.linalg.norm(out[a][0][:, None, :] - out[b][0][None, :, :], axis=2)
            if d.min() < cfg.min_initial_distance_m:
                return None
    return out


def generate_airspace(seed: int, cfg: AirspaceConfig | None = None, name: str | None = None) -> str:
    """The scenario TOML of a seeded airspace (see the module docstring)."""
    cfg = cfg or AirspaceConfig()
    rng = np.random.default_rng(seed)
    for _ in range(_MAX_ATTEMPTS):
        swarms = _draw(rng, cfg)
        if swarms is not None:
            break
    else:
        raise ValueError(
            f"no airspace with swarms {cfg.min_initial_distance_m:g} m apart at start in {_MAX_ATTEMPTS}"
            " draws: widen start_distance_m or lower min_initial_distance_m"
        )
    routes = [float(np.linalg.norm(t - p.mean(axis=0))) for p, _v0, t in swarms]
    t_max = math.ceil((max(routes) / cfg.v0 + cfg.t_margin_s) / 10.0) * 10.0
    name = name or f"airspace-{cfg.swarms}x{cfg.per_swarm}-s{seed}"
    lines = [
        f"# {name}: generated by zenswarm.airspace (seed {seed})",
        f'name = "{name}"',
        f'description = "{cfg.swarms} swarms of {cfg.per_swarm} {cfg.uav_type} UAVs on crossing routes,'
        f" starts {cfg.start_distance_m[0]:g}-{cfg.start_distance_m[1]:g} m from the centre, aim points"
        f' within {cfg.aim_radius_m:g} m of the centre (seed {seed})"',
        f"dt = {_f(cfg.dt)}",
        f"t_max = {_f(t_max)}",
        f"d0 = {_f(cfg.d0)}",
        f"seed = {seed}",
    ]
    if cfg.v0 != 5.0:
        lines += ["", "[params]", f"v0 = {_f(cfg.v0)}"]
    if cfg.range_m is not None:
        lines += ["", "[comm]", f"range = {_f(cfg.range_m)}"]
        if cfg.timeout_s is not None:
            lines += [f"timeout = {_f(cfg.timeout_s)}"]
    n = 0
    for s, (positions, velocity, target) in enumerate(swarms):
        lines += [
            "",
            "[[swarm]]",
            f'label = "{label(s)}"',
            f'uav_type = "{cfg.uav_type}"',
            f"target = {_v(target)}",
        ]
        for p in positions:
            n += 1
            lines += [
                "",
                "[[swarm.uav]]",
                f'id = "uav{n}"',
                f"position = {_v(p)}",
                f"velocity = {_v(velocity, 9)}",
            ]
    text = "\n".join(lines) + "\n"
    parse_scenario(text, source=f"<generated {name}>")  # (raises if the generator broke the format)
    return text


def airspace_scenario(seed: int, cfg: AirspaceConfig | None = None) -> Scenario:
    """`generate_airspace` parsed."""
    return parse_scenario(generate_airspace(seed, cfg), source=f"<airspace seed {seed}>")
