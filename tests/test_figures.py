"""The run figures as a reader of a paper sees them: sizes and formats, the top view's aspect,
ids on the tracks, distinct pair colours, intra-swarm dips and recording gaps marked, the
time-series figure, and an animation with one frame per sampled step."""

from __future__ import annotations

import dataclasses
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from tests.helpers import PAPER, with_t_max
from zenswarm.analysis import plots
from zenswarm.analysis.outputs import write_outputs
from zenswarm.cli import main
from zenswarm.engine import simulate
from zenswarm.scenario import load_scenario
from zenswarm.trajectory import Trajectory


@pytest.fixture(scope="module")
def paper_4(tmp_path_factory: pytest.TempPathFactory) -> Trajectory:
    return simulate(load_scenario(with_t_max(PAPER[3], 60.0, tmp_path_factory.mktemp("sc"))))


@pytest.fixture(scope="module")
def short_4(tmp_path_factory: pytest.TempPathFactory) -> Trajectory:
    return simulate(load_scenario(with_t_max(PAPER[3], 20.0, tmp_path_factory.mktemp("sc"))))


@pytest.fixture(scope="module")
def paper_1(tmp_path_factory: pytest.TempPathFactory) -> Trajectory:
    return simulate(load_scenario(with_t_max(PAPER[0], 60.0, tmp_path_factory.mktemp("sc"))))


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


@pytest.mark.slow
def test_an_animation_has_one_frame_per_sampled_step(tmp_path: Path, short_4: Trajectory) -> None:
    run = tmp_path / "run"
    write_outputs(short_4, run, plots=False)
    assert main(["report", str(run), "--no-plots"]) == 0  # no figures, no animation
    assert not (run / "animation.gif").exists()
    assert main(["report", str(run), "--animate", "--animate-every", "10"]) == 0
    with Image.open(run / "animation.gif") as gif:
        frames = gif.n_frames
    samples = len(short_4.t)  # 201: frames at 0, 10, …, 200
    assert frames == len(range(0, samples, 10)) == len(plots.animation_frames(short_4, 10)) == 21
    assert plots.animation_frames(short_4, 7)[-1] == samples - 1  # the last sample always shown


@pytest.mark.parametrize(("flag", "value"), [("--animate-every", "0"), ("--fps", "0"), ("--no-plots", None)])
def test_a_bad_animation_flag_is_one_line(tmp_path: Path, capsys, flag: str, value: str | None) -> None:
    assert main(["report", str(tmp_path), "--animate", flag, *([value] if value else [])]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err


@pytest.mark.slow
def test_formats_and_paper_sizes(tmp_path: Path, short_4: Trajectory) -> None:
    run = tmp_path / "run"
    write_outputs(short_4, run, plots=False)
    assert main(["report", str(run), "--format", "pdf", "--figsize", "page"]) == 0
    assert main(["report", str(run), "--format", "svg"]) == 0
    for name in ("trajectories", "distances", "timeseries"):
        assert (run / f"{name}.pdf").read_bytes().startswith(b"%PDF")
        assert b"<svg" in (run / f"{name}.svg").read_bytes()[:500]
    for size, width in (("column", 3.5), ("page", 7.16)):
        out = plots.plot_all(short_4, size=size)
        for data in out.values():
            assert png_size(data)[0] == round(width * plots.PAPER_DPI)
    fig = plots.plot_timeseries(short_4, size="column")
    try:
        assert all(t.get_fontsize() <= 8.0 for ax in fig.axes for t in ax.get_yticklabels())
    finally:
        plots.close(fig)


def test_the_top_view_is_at_equal_aspect_or_says_how_much_it_is_stretched(
    paper_1: Trajectory, paper_4: Trajectory
) -> None:
    fig = plots.plot_trajectories(paper_4)  # a crossing swarm: the tracks span both axes
    try:
        top = fig.axes[1]
        assert top.get_aspect() == 1.0 and "equal aspect" in top.get_title()
        texts = {t.get_text() for t in top.texts}
        assert set(paper_4.ids) <= texts  # every track carries its UAV id
    finally:
        plots.close(fig)
    fig = plots.plot_trajectories(paper_1)  # head-on along x: a few tens of metres in y
    try:
        top = fig.axes[1]
        assert top.get_aspect() == "auto" and "stretched ×" in top.get_title()
        x0, x1 = top.get_xlim()
        y0, y1 = top.get_ylim()
        box = top.get_window_extent()
        stretch = (box.height / (y1 - y0)) / (box.width / (x1 - x0))
        assert stretch > plots.TOP_VIEW_MAX_STRETCH and f"×{stretch:.0f}" in top.get_title()
    finally:
        plots.close(fig)


@pytest.mark.parametrize("n", [3, 8, 9, 15, 18, 28])
def test_pair_colours_are_distinct_and_never_grey_or_black(n: int) -> None:
    colours = [to_rgb(c) for c in plots.pair_colours(n)]
    assert len(set(colours)) == n
    for r, g, b in colours:
        assert max(r, g, b) - min(r, g, b) > 0.1  # not a grey (intra-swarm) nor black (closest)


def with_intra_dip_and_gap(traj: Trajectory) -> Trajectory:
    """`traj` with uav1 pushed within 5 m of uav2 over 30-35 s and no state at all in 45-47 s."""
    pos = traj.position.copy()
    t = traj.t
    dip = (t >= 30) & (t <= 35)
    pos[dip, 0] = pos[dip, 1] + np.array([0.0, 5.0, 0.0])
    pos[(t >= 45) & (t <= 47)] = np.nan
    vel = traj.velocity.copy()
    vel[(t >= 45) & (t <= 47)] = np.nan
    return dataclasses.replace(traj, position=pos, velocity=vel)


def colours_of(fig, colour: str) -> int:
    rgb = to_rgb(colour)
    return sum(1 for ax in fig.axes for line in ax.get_lines() if to_rgb(line.get_color()) == rgb)


def test_intra_swarm_dips_and_gaps_are_marked(paper_4: Trajectory) -> None:
    marked = with_intra_dip_and_gap(paper_4)
    assert plots.gaps(marked) == [(45.0, 47.0)]
    assert plots.gaps(paper_4) == []
    for make in (plots.plot_distances, plots.plot_timeseries):
        clean, fig = make(paper_4), make(marked)
        try:
            assert colours_of(clean, plots.INTRA_DIP_COLOUR) == 0
            assert colours_of(fig, plots.INTRA_DIP_COLOUR) > 0
            spans = [
                p
                for ax in fig.axes
                for p in ax.patches
                if to_rgb(p.get_facecolor()[:3]) == to_rgb(plots.GAP_COLOUR)
            ]
            assert spans and all(abs(p.get_x() - 44.95) < 1e-9 for p in spans)
            labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
            assert "no state recorded (gap)" in labels
        finally:
            plots.close(clean)
            plots.close(fig)


def test_the_time_series_figure_has_a_panel_per_series(paper_4: Trajectory) -> None:
    fig = plots.plot_timeseries(paper_4)
    try:
        labels = [ax.get_ylabel() for ax in fig.axes]
        assert labels == [
            "speed (m/s)",
            "turn rate (°/s)",
            "pitch (°)",
            "nearest other-\nswarm UAV (m)",
            "nearest same-\nswarm UAV (m)",
            "avoidance\nactive",
        ]
        ticks = [t.get_text() for t in fig.axes[-1].get_yticklabels()]
        assert sorted(ticks) == sorted(paper_4.ids)
        assert fig.axes[-1].collections  # paper-4's encounter makes the rule act
        assert len(fig.axes[0].get_lines()) == len(paper_4.ids)
    finally:
        plots.close(fig)


def battery_rows() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for n, (swarms, inter, intra) in enumerate(
        [(2, 19.0, 21.0), (2, 12.0, 20.0), (3, 18.0, 9.0), (3, 17.5, None)]
    ):
        passed = inter >= 15.0
        rows.append(
            {
                "scene": f"s{n}",
                "swarms": swarms,
                "d0": 15.0,
                "passed": passed,
                "min_inter_swarm_distance_m": inter,
                "min_intra_swarm_distance_m": intra,
            }
        )
    rows.append({"scene": "crashed", "error": "RuntimeError: x", "passed": False})
    return rows


def test_the_battery_figure_shows_every_scene_by_swarm_count() -> None:
    fig = plots.plot_battery(battery_rows(), "b")
    try:
        inter, intra = fig.axes
        assert [t.get_text() for t in inter.get_xticklabels()] == ["2 swarms\n1/2 < d0", "3 swarms\n0/2 < d0"]
        assert [t.get_text() for t in intra.get_xticklabels()] == ["2 swarms\n0/2 < d0", "3 swarms\n1/1 < d0"]
        failed = [line for line in inter.get_lines() if line.get_marker() == "x"]
        assert sum(len(line.get_ydata()) for line in failed) == 1 and failed[0].get_ydata()[0] == 12.0
        assert "5 scenes, 3 passed" in fig._suptitle.get_text()  # type: ignore[union-attr]
    finally:
        plots.close(fig)


def test_battery_rows_carry_the_runs_min_intra_swarm_distance(paper_4: Trajectory) -> None:
    from zenswarm.analysis.battery_run import scene_metrics
    from zenswarm.analysis.metrics import run_metrics

    row = scene_metrics(paper_4, 15.0)
    assert row["min_intra_swarm_distance_m"] == round(run_metrics(paper_4)["min_intra_swarm_distance_m"], 4)


def test_battery_run_refuses_a_figure_of_an_unknown_format(tmp_path: Path, capsys) -> None:
    assert main(["battery-run", str(tmp_path), "--figure", str(tmp_path / "f.jpg")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--figure" in err and ".png" in err


def test_an_mp4_is_written_only_where_ffmpeg_is_on_path(
    tmp_path: Path, short_4: Trajectory, monkeypatch
) -> None:
    from zenswarm.analysis import outputs

    saved: list[str] = []

    def fake_save(anim: object, path: Path, fps: int) -> None:
        saved.append(path.suffix)
        path.write_bytes(b"x")
        anim._draw_was_started = True  # type: ignore[attr-defined]  # (matplotlib warns of an unsaved animation)

    monkeypatch.setattr(plots, "save_animation", fake_save)
    options = outputs.FigureOptions(animate_every=50)
    monkeypatch.setattr(outputs.shutil, "which", lambda name: None)
    assert [p.name for p in outputs.write_animation(short_4, tmp_path, options)] == ["animation.gif"]
    monkeypatch.setattr(outputs.shutil, "which", lambda name: "/usr/bin/ffmpeg" if name == "ffmpeg" else None)
    assert [p.name for p in outputs.write_animation(short_4, tmp_path, options)] == [
        "animation.gif",
        "animation.mp4",
    ]
    assert saved == [".gif", ".gif", ".mp4"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "animation.gif",
        "animation.mp4",
    ]  # no partial files


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not on PATH")
def test_a_real_mp4_has_one_frame_per_sampled_step(tmp_path: Path, short_4: Trajectory) -> None:
    from zenswarm.analysis.outputs import FigureOptions, write_animation

    write_animation(short_4, tmp_path, FigureOptions(animate_every=20))
    probe = subprocess.run(
        [
            "ffprobe",
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=nb_read_frames",
            "-of",
            "csv=p=0",
            str(tmp_path / "animation.mp4"),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert int(probe.stdout.strip()) == len(plots.animation_frames(short_4, 20)) == 11
