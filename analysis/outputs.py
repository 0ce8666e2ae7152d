"""Run folders: metrics.json, trajectory.npz and the two figures, written atomically.

Layout of `out_dir` (created if missing)::

    metrics.json      run_metrics(traj) and the run's link conditions ("comm", "seed"),
                      pretty-printed, sorted keys
    trajectory.npz    t (T,) s; ids, swarm, uav_type (N,) str; target (N, 3) m;
                      position (T, N, 3) m; velocity (T, N, 3) m/s (NaN once a swarm has left);
                      scenario, engine (0-d str); params_json, arrival_time_json (0-d str, JSON)
    trajectories.png  3D trajectories (only with plots=True)
    distances.png     pairwise distances (only with plots=True)
    timeseries.png    per-UAV speed, turn rate, pitch, nearest distances, avoidance (plots=True)
    realtime.png      a realtime run: stale decisions and achieved rate (plots=True, realtime runs)
    animation.gif     the top view animated (only when asked: `FigureOptions.animate_every`),
                      and animation.mp4 where ffmpeg is on PATH

The figures are PNG unless `FigureOptions.fmt` says pdf or svg (the suffix follows), at the
screen size or a paper width (`FigureOptions.size`: column, page).

matplotlib is imported only inside the functions that draw, so `plots=False` never imports it.
Every file is written atomically (`zenswarm.files.atomic_write`).
"""

from __future__ import annotations

import io
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from zenswarm.analysis.metrics import run_metrics
from zenswarm.files import atomic_write
from zenswarm.params import Params
from zenswarm.trajectory import Trajectory

if TYPE_CHECKING:
    from zenswarm.analysis.realtime import RealtimeSeries

METRICS_FILE = "metrics.json"
TRAJECTORY_FILE = "trajectory.npz"
FIGURE_FILES = ("trajectories.png", "distances.png", "timeseries.png")
ANIMATION_FILE = "animation.gif"
REALTIME_FIGURE = "realtime.png"
NPZ_FORMAT = 1
"""Version of the trajectory.npz layout (stored as `format`)."""


def metrics_json(metrics: dict[str, Any]) -> bytes:
    """The metrics dict as pretty JSON with sorted keys (strict JSON: no NaN)."""
    return (json.dumps(metrics, indent=2, sort_keys=True, allow_nan=False) + "\n").encode()


def trajectory_npz(traj: Trajectory) -> bytes:
    """The self-contained trajectory.npz content (see the module docstring)."""
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        format=np.array(NPZ_FORMAT),
        t=np.asarray(traj.t, dtype=np.float64),
        ids=np.array(traj.ids, dtype=str),
        swarm=np.array(traj.swarm, dtype=str),
        uav_type=np.array(traj.uav_type, dtype=str),
        target=np.asarray(traj.target, dtype=np.float64).reshape(-1, 3),
        position=np.asarray(traj.position, dtype=np.float64),
        velocity=np.asarray(traj.velocity, dtype=np.float64),
        scenario=np.array(traj.scenario),
        engine=np.array(traj.engine),
        params_json=np.array(msgspec.json.encode(traj.params).decode()),
        arrival_time_json=np.array(json.dumps(traj.arrival_time, sort_keys=True)),
    )
    return buf.getvalue()


def read_trajectory(npz_path: Path) -> Trajectory:
    """Load a trajectory.npz written by `write_outputs` back into a `Trajectory` (exact round trip)."""
    with np.load(npz_path, allow_pickle=False) as z:
        params = msgspec.json.decode(str(z["params_json"]).encode(), type=Params)
        arrival = json.loads(str(z["arrival_time_json"]))
        return Trajectory(
            scenario=str(z["scenario"]),
            engine=str(z["engine"]),
            params=params,
            t=np.array(z["t"], dtype=np.float64),
            ids=[str(x) for x in z["ids"]],
            swarm=[str(x) for x in z["swarm"]],
            uav_type=[str(x) for x in z["uav_type"]],
            target=np.array(z["target"], dtype=np.float64),
            position=np.array(z["position"], dtype=np.float64),
            velocity=np.array(z["velocity"], dtype=np.float64),
            arrival_time={str(k): (None if v is None else float(v)) for k, v in arrival.items()},
        )


@dataclass(frozen=True, slots=True)
class FigureOptions:
    """How a run's figures are written: `fmt` png | pdf | svg, `size` default | column | page
    (`analysis.plots.WIDTHS`), and an animation of every `animate_every`-th sample at `fps`
    frames per second (None: none)."""

    fmt: str = "png"
    size: str = "default"
    animate_every: int | None = None
    fps: int = 10


def write_figures(traj: Trajectory, out_dir: Path, options: FigureOptions | None = None) -> list[Path]:
    """Render the run's figures (`FIGURE_FILES`, in `options.fmt`) and the animation if asked into
    `out_dir` (imports matplotlib)."""
    from zenswarm.analysis.plots import plot_all

    opt = options or FigureOptions()
    written = []
    for name, data in plot_all(traj, fmt=opt.fmt, size=opt.size).items():  # type: ignore[arg-type]
        path = out_dir / name
        atomic_write(path, data)
        written.append(path)
    if opt.animate_every is not None:
        written += write_animation(traj, out_dir, opt)
    return written


def write_animation(traj: Trajectory, out_dir: Path, options: FigureOptions) -> list[Path]:
    """animation.gif, and animation.mp4 where ffmpeg is on PATH: one frame per sampled step
    (`analysis.plots.animation_frames`). Each is written to a temporary name and renamed."""
    from zenswarm.analysis.plots import animate, close, save_animation

    assert options.animate_every is not None
    anim = animate(traj, options.animate_every, size=options.size)  # type: ignore[arg-type]
    written = []
    try:
        for name in [ANIMATION_FILE, *(["animation.mp4"] if shutil.which("ffmpeg") else [])]:
            path = out_dir / name
            part = path.with_name(f".{name}.part{path.suffix}")
            try:
                save_animation(anim, part, options.fps)
                part.replace(path)
            finally:
                part.unlink(missing_ok=True)
            written.append(path)
    finally:
        close(anim._fig)
    return written


RUN_INFO_KEYS = ("comm", "seed", "rejected")
"""Keys of metrics.json that describe how the run was made, not what it did (kept by `render_report`)."""


def write_outputs(
    traj: Trajectory,
    out_dir: Path,
    *,
    plots: bool = True,
    run_info: dict[str, Any] | None = None,
    realtime: tuple[dict[str, Any], RealtimeSeries] | None = None,
    figures: FigureOptions | None = None,
) -> dict[str, Any]:
    """Write metrics.json, trajectory.npz and (if `plots`) the figures; returns the metrics dict.

    `run_info` (the link conditions and seed, `RUN_INFO_KEYS`) joins the metrics. A realtime run's
    `realtime` (section, series: `analysis.realtime`) becomes the metrics' `realtime` section and
    the figure realtime.png."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = {**run_metrics(traj), **(run_info or {})}
    if realtime is not None:
        metrics["realtime"] = realtime[0]
    atomic_write(out_dir / TRAJECTORY_FILE, trajectory_npz(traj))
    atomic_write(out_dir / METRICS_FILE, metrics_json(metrics))
    if plots:
        write_figures(traj, out_dir, figures)
        if realtime is not None:
            from zenswarm.analysis.plots import close, figure_bytes, plot_realtime

            fmt = (figures or FigureOptions()).fmt
            fig = plot_realtime(realtime[1], traj.scenario)
            try:
                atomic_write(out_dir / REALTIME_FIGURE.replace(".png", f".{fmt}"), figure_bytes(fig, fmt))  # type: ignore[arg-type]
            finally:
                close(fig)
    return metrics


def render_report(
    out_dir: Path, *, plots: bool = True, figures: FigureOptions | None = None
) -> dict[str, Any]:
    """Recompute metrics.json and (if `plots`) redraw the figures from `out_dir`/trajectory.npz.

    Raises FileNotFoundError if the folder holds no trajectory.npz."""
    out_dir = Path(out_dir)
    npz = out_dir / TRAJECTORY_FILE
    if not npz.is_file():
        raise FileNotFoundError(f"{npz}: no such file (not a zenswarm run folder?)")
    traj = read_trajectory(npz)
    metrics = run_metrics(traj)
    old = out_dir / METRICS_FILE
    if old.is_file():  # how the run was made is not in the trajectory: keep it
        previous = json.loads(old.read_text())
        metrics.update({k: previous[k] for k in RUN_INFO_KEYS if k in previous})
    atomic_write(out_dir / METRICS_FILE, metrics_json(metrics))
    if plots:
        write_figures(traj, out_dir, figures)
    return metrics


def realtime_warning(metrics: dict[str, object]) -> str | None:
    """The warning line of an overloaded realtime run (None if it kept up, or is not realtime)."""
    rt = metrics.get("realtime")
    if not isinstance(rt, dict) or not rt.get("overloaded"):
        return None
    return (
        "warning: realtime run overloaded ("
        + "; ".join(rt.get("overload_reasons") or [])
        + "): its figures are not those of the requested rate; see metrics.json 'realtime' and "
        "realtime.png, or find the sustainable rate with `python -m benchmarks.realtime_rate`"
    )


def summary_line(metrics: dict[str, object]) -> str:
    """One line a user reads first: separation, arrival, run length."""
    pair = metrics.get("min_inter_swarm_pair") or ["-", "-"]
    assert isinstance(pair, list)
    d = metrics.get("min_inter_swarm_distance_m")
    at = metrics["min_inter_swarm_time_s"]
    dist = "n/a (one swarm)" if d is None else f"{d:.2f} m ({pair[0]}-{pair[1]} at {at} s)"
    return (
        f"min inter-swarm distance {dist}, safe distance {metrics['safe_distance_m']} m, "
        f"violations {metrics['violations']}, all arrived: {metrics['all_arrived']}, "
        f"t_end {metrics['t_end_s']} s"
    )
