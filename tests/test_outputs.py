"""Run folders: write/read round trip, report re-rendering, and no matplotlib with plots=False."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPO
from tests.test_metrics import hand_trajectory
from zenswarm.analysis.outputs import read_trajectory, render_report, write_outputs

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_write_read_round_trip(tmp_path: Path):
    tr = hand_trajectory()
    metrics = write_outputs(tr, tmp_path / "run", plots=False)
    out = tmp_path / "run"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.npz"]
    text = (out / "metrics.json").read_text()
    assert json.loads(text) == metrics
    assert text.index('"all_arrived"') < text.index('"violations"')  # sorted keys
    back = read_trajectory(out / "trajectory.npz")
    assert (back.scenario, back.engine, back.ids, back.swarm, back.uav_type) == (
        tr.scenario,
        tr.engine,
        tr.ids,
        tr.swarm,
        tr.uav_type,
    )
    assert back.params == tr.params
    assert back.arrival_time == tr.arrival_time
    for name in ("t", "target", "position", "velocity"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))
    with np.load(out / "trajectory.npz", allow_pickle=False) as z:
        assert z["position"].shape == (5, 3, 3)
        assert z["ids"].dtype.kind == "U"


def test_params_survive_the_round_trip(tmp_path: Path):
    tr = hand_trajectory()
    custom = tr.params.with_overrides(
        {"tau_c": 1.0, "avoidance": {"rule": "paper", "k_cpa": 7.5}, "combine": "exclusive"}, source="test"
    )
    fields = {f: getattr(tr, f) for f in tr.__dataclass_fields__}
    write_outputs(type(tr)(**{**fields, "params": custom}), tmp_path, plots=False)
    assert read_trajectory(tmp_path / "trajectory.npz").params == custom


def test_render_report_recreates_metrics_and_figures(tmp_path: Path):
    tr = hand_trajectory()
    first = write_outputs(tr, tmp_path, plots=False)
    (tmp_path / "metrics.json").unlink()
    again = render_report(tmp_path)
    assert again == first
    assert json.loads((tmp_path / "metrics.json").read_text()) == first
    for name in ("trajectories.png", "distances.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_render_report_needs_a_run_folder(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match=r"trajectory\.npz"):
        render_report(tmp_path)


def test_no_plots_never_imports_matplotlib(tmp_path: Path):
    script = f"""
import sys
from pathlib import Path
from tests.test_metrics import hand_trajectory
from zenswarm.analysis.outputs import render_report, write_outputs
import zenswarm.analysis, zenswarm.analysis.fitness, zenswarm.analysis.metrics
write_outputs(hand_trajectory(), Path({str(tmp_path)!r}), plots=False)
render_report(Path({str(tmp_path)!r}), plots=False)
assert (Path({str(tmp_path)!r}) / "metrics.json").is_file()
print("matplotlib" in sys.modules)
"""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-c", script],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"
