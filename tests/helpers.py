"""Independent oracles for the tests: straightforward numpy over a Trajectory, not the product's metrics."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from zenswarm.trajectory import Trajectory

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
PAPER = [SCENARIOS / f"paper-{n}.toml" for n in (1, 2, 3, 4)]
SYNTHETIC = [SCENARIOS / f"t{n}.toml" for n in range(1, 7)]


def with_t_max(source: Path, t_max: float, folder: Path) -> Path:
    """A copy of the scenario file `source` in `folder` whose run lasts `t_max` [s]."""
    text, n = re.subn(r"(?m)^t_max = .*$", f"t_max = {t_max!r}", source.read_text())
    assert n == 1, f"{source}: no top-level t_max"
    path = folder / source.name
    path.write_text(text)
    return path


def pair_distances(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, N) distances (NaN where a UAV is gone) and the (N, N) different-swarm mask."""
    p = traj.position
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    labels = np.array(traj.swarm)
    return d, labels[:, None] != labels[None, :]


def min_inter_swarm(traj: Trajectory) -> float:
    d, inter = pair_distances(traj)
    return float(np.nanmin(np.where(inter[None], d, np.nan)))


def min_intra_swarm(traj: Trajectory, after_s: float) -> float:
    d, inter = pair_distances(traj)
    n = d.shape[1]
    same = ~inter & ~np.eye(n, dtype=bool)
    late = traj.t >= after_s - 1e-9
    return float(np.nanmin(np.where(same[None], d[late], np.nan)))


def turn_angles(traj: Trajectory) -> np.ndarray:
    """(T-1, N) angle between consecutive velocities [rad], NaN where a UAV is gone."""
    a, b = traj.velocity[:-1], traj.velocity[1:]
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.arctan2(cross, dot)


def pitch_angles(traj: Trajectory) -> np.ndarray:
    v = traj.velocity
    return np.arcsin(v[..., 2] / np.linalg.norm(v, axis=-1))
