"""`zenswarm sweep`: the sweep file, the resolved plan, batched execution, resuming, figures, launch."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import pytest

from tests.helpers import SCENARIOS
from zenswarm.analysis.metrics import run_metrics
from zenswarm.cli import main
from zenswarm.engine import simulate
from zenswarm.sweep.execute import PREFIX, Outcome, Progress, execute, make_tasks, metric_cells, samples
from zenswarm.sweep.plan import Plan, SweepError, format_value, load_sweep


def _write(tmp_path: Path, body: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(body, encoding="utf-8")
    return path


def _rel(tmp_path: Path, scenario: str) -> str:
    return Path(os.path.relpath(SCENARIOS / scenario, tmp_path)).as_posix()


def _small(tmp_path: Path, t_max: float = 40.0) -> Path:
    """2 t-scenarios (relative paths) × 2 seeds × (w1: 2 × m_on: 2) = 16 runs of 40 s."""
    return _write(
        tmp_path,
        f"""
scenarios = ["{_rel(tmp_path, "t1.toml")}", "{_rel(tmp_path, "t2.toml")}"]
seeds = [0, 1]
[params]
t_max = {t_max}
[grid]
w1 = [200, 427.0]
"avoidance.m_on" = [0.5, 2.0]
""",
    )


def _quiet(plan: Plan, out: Path, workers: int = 1) -> tuple[Outcome, list[dict[str, str]]]:
    return execute(plan, out, workers=workers, stream=io.StringIO(), log=lambda _m: None)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def test_small_sweep_writes_a_row_per_run_with_the_grid_and_every_scalar_metric(tmp_path, capsys):
    sweep = _small(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 16
    with (out / "results.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header[:7] == [*PREFIX, "w1", "avoidance.m_on", "runtime"]
    plan = load_sweep(sweep)
    expected = sorted(metric_cells(run_metrics(simulate(plan.runs[0].scenario))))
    assert header[7:] == expected  # every metric of metrics.json that is not a table
    assert "min_inter_swarm_distance_m" in header and "violations" in header and "per_uav" not in header
    assert {(r["scenario"], r["seed"], r["w1"], r["avoidance.m_on"]) for r in rows} == {
        (s, seed, w1, m)
        for s in ("t1", "t2")
        for seed in ("0", "1")
        for w1 in ("200.0", "427.0")  # normalised to the parameter's type
        for m in ("0.5", "2.0")
    }
    assert {r["source"] for r in rows} == {_rel(tmp_path, "t1.toml"), _rel(tmp_path, "t2.toml")}
    assert {r["runtime"] for r in rows} == {"engine"}
    assert (out / "sweep.json").is_file()
    for name in ("by-w1.png", "by-avoidance.m_on.png", "heatmap-w1-avoidance.m_on.png"):
        assert (out / name).stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "2 scenes × 2 seeds × 4 grid points" in text and "= 16 runs" in text


def test_batched_rows_equal_separate_simulate_runs(tmp_path):
    """Runs stacked into fleets (two workers, spawn pool) give the metrics of `simulate` exactly."""
    sweep = _write(
        tmp_path,
        f"""
scenarios = ["{_rel(tmp_path, "paper-1.toml")}", "{_rel(tmp_path, "paper-3.toml")}"]
seeds = [0]
[params]
t_max = 60.0
[grid]
w1 = [200.0, 427.0]
k = [10.0, 20.0]
"avoidance.m_on" = [0.5, 1.0]
""",
    )
    plan = load_sweep(sweep)
    tasks = make_tasks(plan.runs, workers=2)
    assert len(tasks) == 2  # w1 and k are per-row gains; m_on splits the stacks
    assert all(len(t) == 8 for t in tasks)
    outcome, rows = _quiet(plan, tmp_path / "out", workers=2)
    assert (outcome.flown, outcome.failed) == (16, 0)
    by = {(r["scenario"], r["w1"], r["k"], r["avoidance.m_on"]): r for r in rows}
    for run in plan.runs:
        ref = metric_cells(run_metrics(simulate(run.scenario)))
        row = by[(run.scene.name, *(repr(v) for v in run.values.values()))]
        assert row["min_inter_swarm_distance_m"] == ref["min_inter_swarm_distance_m"]
        assert {k: v for k, v in row.items() if k in ref and k != "engine"} == {
            k: v for k, v in ref.items() if k != "engine"
        }
        assert (row["engine"], ref["engine"]) == ("numpy-batch", "numpy")


def test_stacked_runs_under_imperfect_links_equal_separate_simulate_runs(tmp_path):
    """Runs with delay, jitter, loss, noise, range and a timeout stack across scenes and seeds (each
    run its own seed, rows of different k in one stack) and give the metrics of `simulate` exactly."""
    sweep = _write(
        tmp_path,
        f"""
scenarios = ["{_rel(tmp_path, "paper-4.toml")}"]
battery = {{ count = 1, seed = 3 }}
seeds = [0, 1]
[params]
t_max = 40.0
[grid]
params = ["vo.toml", "paper.toml"]
k = [15.0, 20.0]
delay = [1.0]
delay_jitter = [0.3]
loss = [0.2]
noise = [1.0]
range = [120.0]
timeout = [4.0]
prediction = ["constant_velocity"]
""",
    )
    _write(tmp_path, '[avoidance]\nrule = "vo"\n', "vo.toml")
    _write(tmp_path, '[avoidance]\nrule = "paper"\n', "paper.toml")
    plan = load_sweep(sweep)
    assert len(plan.runs) == 16
    tasks = make_tasks(plan.runs, workers=1)
    assert sorted(len(t) for t in tasks) == [8, 8]  # one stack per rule: scenes, seeds and k mixed
    outcome, rows = _quiet(plan, tmp_path / "out", workers=2)
    assert (outcome.flown, outcome.failed) == (16, 0)
    by = {(r["scenario"], r["seed"], r["params"], r["k"]): r for r in rows}
    flown: dict[tuple[str, str, str], list[dict[str, str]]] = {}
    for run in plan.runs:
        ref = metric_cells(run_metrics(simulate(run.scenario)))
        row = by[(run.scene.name, str(run.seed), run.values["params"], repr(run.values["k"]))]
        assert {k: v for k, v in row.items() if k in ref and k != "engine"} == {
            k: v for k, v in ref.items() if k != "engine"
        }
        assert row["engine"] == "numpy-batch"
        flown.setdefault((row["scenario"], row["params"], row["k"]), []).append(row)
    for a, b in flown.values():  # each run flew its own seed's links
        assert a["seed"] != b["seed"] and a["fitness"] != b["fitness"]


def test_axes_scan_one_key_at_a_time_around_the_first_values_and_params_files_apply(tmp_path, capsys):
    sweep = _write(
        tmp_path,
        f"""
scenarios = ["{_rel(tmp_path, "t1.toml")}"]
[grid]
params = ["a.toml", "b.toml"]
[axes]
delay = [0.0, 1.0, 2.0]
range = ["none", 100.0]
loss = [0.0]
""",
    )
    _write(tmp_path, "w1 = 300.0\n", "a.toml")
    _write(tmp_path, 'w1 = 350.0\n[avoidance]\nrule = "vo"\n', "b.toml")  # t1 flies the paper rule
    plan = load_sweep(sweep)
    assert plan.keys == ("params", "delay", "range", "loss")
    points = {(r.values["params"], r.values["delay"], r.values["range"]) for r in plan.runs}
    assert len(plan.runs) == len(points) == 8 and plan.points == 8
    assert {(d, rg) for _, d, rg in points} == {(0.0, "none"), (1.0, "none"), (2.0, "none"), (0.0, 100.0)}
    for r in plan.runs:
        comm = r.scenario.comm
        assert (comm.delay, comm.range) == (r.values["delay"], None if r.values["range"] == "none" else 100.0)
        assert r.scenario.params.w1 == (300.0 if r.values["params"] == "a.toml" else 350.0)
        assert r.scenario.params.avoidance.rule == ("paper" if r.values["params"] == "a.toml" else "vo")
    both = _write(tmp_path, sweep.read_text().replace("[axes]", "[axes]\nparams = ['a.toml']"), "both.toml")
    assert main(["sweep", str(both), "--out", str(tmp_path / "out")]) == 2
    assert "field `axes.params`: is also a [grid] key" in capsys.readouterr().err
    missing = _write(tmp_path, sweep.read_text().replace("b.toml", "nope.toml"), "missing.toml")
    assert main(["sweep", str(missing), "--out", str(tmp_path / "out")]) == 2
    assert "field `grid.params[1]`" in capsys.readouterr().err


def test_tasks_are_equal_stacks_one_per_worker_unless_memory_caps_them(tmp_path):
    plan = load_sweep(
        _write(tmp_path, f"scenarios = ['{_rel(tmp_path, 'paper-?.toml')}']\n[grid]\nk = [1.0, 2.0, 3.0]\n")
    )
    assert len(plan.runs) == 12  # one stack group: k is a per-row gain
    work = {id(r): samples(r.scenario) for r in plan.runs}
    two = make_tasks(plan.runs, workers=2)
    assert len(two) == 2
    sizes = [sum(work[id(r)] for r in t) for t in two]
    assert max(sizes) / min(sizes) < 1.25
    capped = make_tasks(plan.runs, workers=2, max_samples=40_000)
    assert len(capped) > 2
    for t in capped:
        longest = max(r.scenario.params.max_steps + 1 for r in t)
        assert sum(len(r.scenario.uavs) for r in t) * longest <= 40_000 or len(t) == 1
    assert sorted(id(r) for t in capped for r in t) == sorted(work)


def test_a_rerun_flies_only_the_missing_rows(tmp_path):
    sweep = _small(tmp_path, t_max=30.0)
    out = tmp_path / "out"
    plan = load_sweep(sweep)
    first, _ = _quiet(plan, out)
    assert first.flown == 16
    path = out / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]))  # delete the last row
    again, rows = _quiet(plan, out)
    assert (again.skipped, again.flown) == (15, 1)
    after = path.read_text().splitlines(keepends=True)
    assert sorted(after) == sorted(lines)  # the same row, flown again
    assert len(rows) == 16
    path.write_text("".join(after) + after[-1][:25])  # a torn line: a crash mid-write
    torn, _ = _quiet(plan, out)
    assert torn.flown == 0
    assert path.read_text() == "".join(after)
    nothing, _ = _quiet(plan, out)
    assert (nothing.skipped, nothing.flown) == (16, 0)


def test_a_sweep_with_other_keys_refuses_the_folder(tmp_path):
    out = tmp_path / "out"
    _quiet(load_sweep(_small(tmp_path, 20.0)), out)
    other = _write(tmp_path, f'scenarios = ["{_rel(tmp_path, "t1.toml")}"]\n[grid]\nk = [1.0]\n', "b.toml")
    with pytest.raises(SweepError, match="written by another sweep"):
        _quiet(load_sweep(other), out)


def test_dotted_keys_apply_only_to_their_rule(tmp_path):
    sweep = _write(
        tmp_path,
        f"""
scenarios = ["{_rel(tmp_path, "t1.toml")}"]
[grid]
avoidance = ["paper", "vo"]
"avoidance.m_on" = [0.5, 2.0]
""",
    )
    plan = load_sweep(sweep)
    assert plan.points == 4
    assert [r.values for r in plan.runs] == [
        {"avoidance": "paper", "avoidance.m_on": 0.5},
        {"avoidance": "paper", "avoidance.m_on": 2.0},
        {"avoidance": "vo", "avoidance.m_on": None},  # m_on is no parameter of vo: one run
    ]
    paper = plan.runs[1].scenario.params
    assert (paper.avoidance.rule, paper.avoidance.m_on) == ("paper", 2.0)
    assert plan.runs[2].scenario.params.avoidance.rule == "vo"


def test_battery_scenes_record_their_scene_seed(tmp_path):
    from zenswarm.battery import scene_seed

    sweep = _write(tmp_path, "battery = { count = 3, seed = 7 }\nseeds = [4]\n[grid]\nw1 = [427.0]\n")
    plan = load_sweep(sweep)
    assert [(s.name, s.scene_seed) for s in plan.scenes] == [
        (f"enc-s7-{i:04d}", scene_seed(7, i)) for i in range(3)
    ]
    assert {r.scenario.seed for r in plan.runs} == {4}  # the run seed is passed through


def test_progress_prints_plain_lines_in_a_log():
    stream = io.StringIO()
    progress = Progress(600, 100, stream, every_s=0.0)
    progress.update(20)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("sweep: 120/600 runs (20 %), ") and lines[0].endswith(" s")
    assert lines[-1].startswith("sweep: 120/600 runs (20 %), ") and lines[-1].endswith(", done")


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ("scenarios = ['{t1}']\ncolour = 1\n[grid]\nk = [1.0]\n", "colour"),
        ("scenarios = ['{t1}']\nseeds = 'zero'\n[grid]\nk = [1.0]\n", "seeds"),
        ("scenarios = ['{t1}']\n[grid]\n", "grid"),
        ("scenarios = ['{t1}']\n[grid]\nk = []\n", "grid.k"),
        ("scenarios = ['{t1}']\n[grid]\nk = ['high']\n", "grid.k[0]"),
        ("scenarios = ['{t1}']\n[grid]\nk = [-1.0]\n", "grid.k[0]"),
        ("scenarios = ['nowhere.toml']\n[grid]\nk = [1.0]\n", "scenarios[0]"),
        ("scenarios = ['nowhere-*.toml']\n[grid]\nk = [1.0]\n", "scenarios[0]"),
        ("scenarios = ['{t1}']\n[grid]\nwingspan = [1.0]\n", "grid.wingspan"),
        ("scenarios = ['{t1}']\n[grid]\n'avoidance.m_onn' = [1.0]\n", "grid.avoidance.m_onn"),
        ("scenarios = ['{t1}']\n[grid]\navoidance = ['nope']\n", "grid.avoidance[0]"),
        ("scenarios = ['{t1}']\nmode = 'realtime'\n[grid]\nk = [1.0]\n", "mode"),
        ("scenarios = ['{t1}']\n[params]\nk = 'x'\n[grid]\nw1 = [1.0]\n", "params"),
    ],
)
def test_a_bad_sweep_file_is_one_line_naming_file_and_field(tmp_path, capsys, body, field):
    sweep = _write(tmp_path, body.replace("{t1}", _rel(tmp_path, "t1.toml")))
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"zenswarm: error: {sweep}: field `{field}`"), err
    assert not (tmp_path / "out").exists()


def test_comm_keys_sweep_the_link_conditions_seeded_per_run(tmp_path):
    sweep = _write(
        tmp_path,
        f"scenarios = ['{_rel(tmp_path, 't1.toml')}']\nseeds = [1, 2]\n[params]\nt_max = 45.0\n"
        "[grid]\ndelay = [0.0, 1.0]\nloss = [0.2]\nnoise = [1.0]\n",
    )
    plan = load_sweep(sweep)
    _, rows = _quiet(plan, tmp_path / "out", workers=2)
    assert len(rows) == 4
    by_key = {(r["seed"], r["delay"]): r for r in rows}
    for run in plan.runs:  # each row is `simulate` of the scenario with those links and that seed
        assert run.scenario.comm.delay == float(run.values["delay"])
        expected = run_metrics(simulate(run.scenario))["min_inter_swarm_distance_m"]
        got = by_key[(str(run.seed), format_value(run.values["delay"]))]["min_inter_swarm_distance_m"]
        assert float(got) == expected
    delayed = {by_key[(s, "1.0")]["min_inter_swarm_distance_m"] for s in ("1", "2")}
    assert len(delayed) == 2  # the seed draws the losses and the noise


def test_a_bad_comm_value_is_a_one_line_error(tmp_path, capsys):
    sweep = _write(tmp_path, f"scenarios = ['{_rel(tmp_path, 't1.toml')}']\n[grid]\nloss = [0.1, 1.5]\n")
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(sweep) in err and "loss" in err, err


def test_heatmap_keys_are_checked(tmp_path, capsys):
    sweep = _small(tmp_path)
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "o"), "--heatmap", "w1,k"]) == 2
    assert "--heatmap wants two different swept grid keys" in capsys.readouterr().err


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_launch_sweep_matches_the_engine_row(tmp_path):
    body = f"""
scenarios = ["{_rel(tmp_path, "t1.toml")}"]
{{runtime}}
seeds = [3]
[params]
t_max = 45.0  # t1's closest approach is at 40 s
[grid]
w1 = [300.0]
"avoidance.m_on" = [1.0]
"""
    engine = load_sweep(_write(tmp_path, body.format(runtime=""), "engine.toml"))
    launch = load_sweep(_write(tmp_path, body.format(runtime='runtime = "launch"'), "launch.toml"))
    _, (e_row,) = _quiet(engine, tmp_path / "engine")
    outcome, (l_row,) = _quiet(launch, tmp_path / "launch")
    assert outcome.failed == 0, outcome.errors
    assert l_row["runtime"] == "launch-lockstep"
    assert l_row["min_inter_swarm_distance_m"] == e_row["min_inter_swarm_distance_m"]
    assert 15.0 < float(l_row["min_inter_swarm_distance_m"]) < 20.0  # the encounter was flown
    same = [k for k in e_row if k not in ("runtime", "engine")]
    assert {k: l_row[k] for k in same} == {k: e_row[k] for k in same}
