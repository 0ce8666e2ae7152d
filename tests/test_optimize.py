"""CMA-ES optimisation (docs/spec/model.md §4.3): encoding, scenes, batched evaluator, objective, runner."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from tests.helpers import SCENARIOS
from zenswarm.analysis.fitness import fitness
from zenswarm.analysis.outputs import read_trajectory
from zenswarm.analysis.separation import Safety, safety, trajectory_separation
from zenswarm.cli import main
from zenswarm.engine import simulate
from zenswarm.optimize import scenes as scenes_module
from zenswarm.optimize.batch import BatchStats, run_batch, run_blocks
from zenswarm.optimize.checkpoint import history_without_timing, load_checkpoint, read_history
from zenswarm.optimize.config import RunConfig
from zenswarm.optimize.evaluation import evaluate
from zenswarm.optimize.objective import (
    VIOLATION_COST,
    SceneResult,
    score_trajectories,
    score_trajectory,
    summarize,
)
from zenswarm.optimize.parallel import split_blocks
from zenswarm.optimize.runner import run as run_cma
from zenswarm.optimize.scenes import VALIDATION_SEED, capped, make_scene, make_scenes, split_mix
from zenswarm.optimize.space import DEFAULT_NAMES, Space, parse_names
from zenswarm.params import PAPER_METHOD, PARAM_NAMES, RUN_KEYS, Params, load_params
from zenswarm.scenario import load_scenario

# --- search space ---------------------------------------------------------------------------------


def test_weights_are_log_encoded_and_the_centre_is_one():
    sp = Space(("w1", "w4", "D_safe2"), Params())
    assert sp.decode([0.5, 0.5, 0.5]) == pytest.approx({"w1": 1.0, "w4": 1.0, "D_safe2": 175.0})
    assert sp.decode([0.0, 1.0, 1.0]) == pytest.approx({"w1": 1e-3, "w4": 1e3, "D_safe2": 300.0})
    x = sp.encode({"w1": 427.0, "w4": 548.0, "D_safe2": 150.0})
    assert x[0] == pytest.approx((math.log10(427.0) + 3) / 6)
    assert sp.decode(x) == pytest.approx({"w1": 427.0, "w4": 548.0, "D_safe2": 150.0})


def test_points_outside_the_box_are_evaluated_clipped_and_m_off_covers_m_on():
    sp = Space(("w2", "m_on", "m_off"), Params(avoidance="paper"))
    v = sp.decode([-0.4, 1.7, 0.0])
    assert v["w2"] == pytest.approx(1e-3)
    assert v["m_on"] == pytest.approx(5.0)
    assert v["m_off"] == pytest.approx(5.0)  # raised to m_on (Params requires m_off >= m_on)
    sp.params([-0.4, 1.7, 0.0])  # valid Params


def test_parse_names_expands_groups_and_rejects_unknown_names():
    assert parse_names("default") == DEFAULT_NAMES
    assert parse_names("weights,k") == ("w1", "w2", "w3", "w4", "k")
    with pytest.raises(ValueError, match="cannot optimise"):
        parse_names("w1,bogus")


# --- scenes ---------------------------------------------------------------------------------------


def test_single_swarm_scenes_follow_section_4_3_and_are_seeded():
    for i in range(6):
        s = make_scene(5, "single", i)
        sc = s.scenario
        fleet = sc.fleet()
        n = len(fleet.pos)
        assert 3 <= n <= 9
        assert sc.params.t_max == 100.0
        d = np.linalg.norm(fleet.pos[:, None] - fleet.pos[None], axis=-1)[np.triu_indices(n, 1)]
        assert d.min() >= sc.params.d0
        side = 25.0 * n ** (1 / 3)
        assert np.all(np.abs(fleet.pos) <= [side / 2, side / 2, side / 4])
        assert 600.0 <= np.linalg.norm(fleet.goal[0]) <= 1000.0
        np.testing.assert_allclose(np.linalg.norm(fleet.vel, axis=1), sc.params.v0)
        assert len(sc.labels) == 1
    a, b = make_scenes(5, 2, 1), make_scenes(5, 2, 1)
    assert [x.scenario for x in a] == [y.scenario for y in b]
    assert make_scene(6, "single", 0).scenario != a[0].scenario
    assert split_mix(5, "mixed") == (3, 2)


# --- batched evaluator ------------------------------------------------------------------------------


def _assert_same_run(tr, ref):
    assert tr.steps == ref.steps
    assert tr.arrival_time == ref.arrival_time
    np.testing.assert_array_equal(tr.position, ref.position)  # NaN after the arrival sample in both
    np.testing.assert_array_equal(tr.velocity, ref.velocity)


def test_a_generation_stacked_across_candidates_is_bit_equal_to_simulating_each_block_alone():
    """(candidate, scene) blocks with distinct weights/gains per candidate, stacked per structure group,
    reproduce `simulate` with that candidate's Params bit for bit (NaN after arrival included)."""
    scenes = [
        capped(make_scene(11, "single", 0), 30.0),
        make_scene(11, "multi", 1),  # 3 swarms; CPA threats; arrivals at 67-71 s
        capped(make_scene(11, "multi", 0), 40.0),
    ]
    base = Params().with_overrides(PAPER_METHOD, source="test")  # the method the optimiser tunes
    cands = [
        base,
        base.with_overrides({"w1": 100.0, "w2": 2.0, "w3": 0.01, "w4": 300.0}),
        base.with_overrides({"avoidance": {"k_cpa": 60.0}}),  # same weights as `base`, other CPA gain
        base.with_overrides({"k": 5.0, "w2": 0.05}),
        base.with_overrides({"D_safe2": 100.0}),  # another structure group: its own stack
    ]
    blocks = [(s.scenario, c) for c in cands for s in scenes]
    stats = BatchStats()
    batch = run_blocks(blocks, stats)
    assert stats.stacks == 2
    assert stats.agent_steps == sum(
        int(np.isfinite(tr.position[1:, :, 0]).sum()) for tr in batch
    )  # every flying UAV-step went through one decide call
    kinds = ["multi" if len(sc.labels) > 1 else "single" for sc, _ in blocks]
    batched = score_trajectories(batch, kinds)  # the optimiser's scoring path
    for (sc, c), tr, kind, got in zip(blocks, batch, kinds, batched, strict=True):
        ref = simulate(sc.with_params(c.with_overrides({"t_max": sc.params.t_max})))
        _assert_same_run(tr, ref)
        res = score_trajectory(tr, kind)
        assert got == res  # bit-equal, field by field
        assert res.F_paper == fitness(ref.position, ref.velocity, ref.swarm, ref.params).F
        s = safety(ref.position, ref.swarm, c.d0)
        assert (res.violations, res.penalty, res.min_inter_m) == (s.violations, s.penalty, s.min_distance)
        u = trajectory_separation(ref, c.d0).intra_safety()
        assert (res.intra_violations, res.intra_penalty, res.min_intra_m) == (
            u.violations,
            u.penalty,
            u.min_distance,
        )
    multi = {
        id(c): tr for (sc, c), tr in zip(blocks, batch, strict=True) if sc.name == scenes[1].scenario.name
    }
    arrivals = [t for t in multi[id(cands[0])].arrival_time.values() if t is not None]
    assert len(arrivals) == 3  # every swarm arrived, at different steps
    k = round(min(arrivals) / base.dt)
    assert np.isnan(multi[id(cands[0])].position[k + 1 :]).any()
    # the per-row CPA gain acted: same weights, other k_cpa, another trajectory
    assert not np.array_equal(multi[id(cands[0])].position, multi[id(cands[2])].position, equal_nan=True)


def test_blocks_are_split_over_processes_by_work_keeping_stacks_large():
    scenes = make_scenes(4, 3, 1)
    p = Params()
    weights_only = [p.with_overrides({"w2": 0.1 * (c + 1)}) for c in range(4)]
    pairs = [(c, s) for c in range(4) for s in range(4)]
    parts = split_blocks(weights_only, scenes, pairs, 2)
    assert sorted(cs for pt in parts for cs in pt) == pairs
    assert len(parts) == 2 and all(len(pt) >= 6 for pt in parts)  # one group: split evenly
    structural = [p.with_overrides({"D_safe2": 100.0 + 10 * c}) for c in range(4)]
    parts = split_blocks(structural, scenes, pairs, 2)
    assert sorted(len({c for c, _ in pt}) for pt in parts) == [2, 2]  # whole candidates per part


def test_intra_swarm_safety_counts_same_swarm_pairs_after_settling():
    scene = capped(make_scene(11, "multi", 1), 30.0).scenario
    tr = run_batch([scene], Params())[0]
    s = trajectory_separation(tr, 15.0).intra_safety()
    assert (s.violations, s.penalty) == (0, 0.0) and s.min_distance > 15.0
    s2 = trajectory_separation(
        tr, s.min_distance + 1.0
    ).intra_safety()  # a threshold above the closest counts
    assert s2.violations >= 1 and s2.penalty > 0 and s2.min_distance == s.min_distance
    assert trajectory_separation(tr, 15.0, settle_s=1e9).intra_safety() == Safety(0, 0.0, math.inf)


def test_numpy_pairwise_summation_is_reproduced():
    from zenswarm.analysis.fitness import pairwise_sum

    def add(x, y):
        return y if x is None else x if y is None else x + y

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 5, 9, 11, 12, 15, 23):
        a = rng.standard_normal((50, n, n)) * 10.0 ** rng.uniform(-8, 8, (50, n, n))
        a[:, rng.random((n, n)) < 0.3] = 0.0  # structural zeros are skipped
        flat = a.reshape(50, -1)
        nz = np.flatnonzero(flat.any(axis=0))

        def entry(f, flat=flat, nz=nz):
            return flat[:, f] if f in nz else None

        got = pairwise_sum(entry, add, 0, n * n)
        np.testing.assert_array_equal(np.zeros(50) if got is None else got, a.sum(axis=(1, 2)))


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_batched_scoring_equals_the_reference_on_violations_ties_and_missing_rows(engine, monkeypatch):
    """Inter- and intra-swarm violations, d_ij = d_col exactly, NaN rows, a position without velocity;
    the pair pass compiled (`kernels.score_pairs`) and in NumPy."""
    monkeypatch.setenv("ZENSWARM_ENGINE", engine)
    scenes = [capped(make_scene(11, "multi", s), 30.0).scenario for s in (0, 1)]
    scenes.append(capped(make_scene(11, "single", 2), 30.0).scenario)
    p = Params().with_overrides({"d0": 60.0, "d_col": 40.0})  # wide thresholds: many violations
    trajs = run_batch(scenes, p)
    t0 = trajs[0]
    pos, vel = t0.position.copy(), t0.velocity.copy()
    pos[5, 0], pos[5, 1] = [100.0, 0.0, 0.0], [140.0, 0.0, 0.0]  # a tie: d_01 = d_col exactly
    pos[7:9, 2] = np.nan  # missing rows mid-run
    vel[7:9, 2] = np.nan
    vel[10, 3] = np.nan  # a position without a velocity: not active for the fitness
    relabelled = [f"{s}-{i % 2}" for i, s in enumerate(t0.swarm)]  # neighbours in other swarms: inter hits
    trajs.append(dataclasses.replace(t0, position=pos, velocity=vel, swarm=relabelled))
    kinds = ["multi", "multi", "single", "multi"]
    got = score_trajectories(trajs, kinds)
    ref = [score_trajectory(tr, k) for tr, k in zip(trajs, kinds, strict=True)]
    assert got == ref
    assert sum(r.violations for r in ref) > 0 and sum(r.intra_violations for r in ref) > 0
    for tr, r in zip(trajs, got, strict=True):
        assert r.F_paper == fitness(tr.position, tr.velocity, tr.swarm, tr.params).F
        s = safety(tr.position, tr.swarm, tr.params.d0)
        assert (r.violations, r.penalty, r.min_inter_m) == (s.violations, s.penalty, s.min_distance)


def test_published_fitness_is_invariant_to_scaling_on_single_swarm_scenes():
    """F(0.01·w_pub) = F(w_pub) on two §4.3 scenes (docs/spec/model.md §2.6, §4.4)."""
    scenes = [capped(make_scene(3, "single", i), 50.0).scenario for i in range(2)]
    p = Params()
    scaled = p.with_overrides({k: 0.01 * getattr(p, k) for k in ("w1", "w2", "w3", "w4")}, source="test")
    f = [[score_trajectory(tr, "single").F_paper for tr in run_batch(scenes, q)] for q in (p, scaled)]
    assert min(f[0]) > 0.9
    assert f[1] == pytest.approx(f[0], abs=1e-9)


# --- objective ------------------------------------------------------------------------------------


def _res(f: float, violations: int = 0, penalty: float = 0.0) -> SceneResult:
    return SceneResult("s", "multi", 6, 10, f, violations, penalty, 20.0 if violations == 0 else 10.0, f, 1.0)


def test_violations_dominate_the_objective():
    perfect_but_unsafe = summarize([_res(1.0), _res(1.0, violations=1, penalty=1e-6)])
    safe_but_poor = summarize([_res(0.0), _res(0.0)])
    assert safe_but_poor.J > perfect_but_unsafe.J
    assert perfect_but_unsafe.violating_scenes == 1
    shallow = summarize([_res(0.5, 3, 0.1)])
    deep = summarize([_res(0.5, 3, 5.0)])
    assert shallow.J > deep.J > 0.5 - VIOLATION_COST - 1
    assert pytest.approx(0.7) == summarize([_res(0.8), _res(0.6)]).J
    squeezed = summarize(
        [_res(1.0), SceneResult("s", "multi", 6, 10, 1.0, 0, 0.0, 20.0, 1.0, 1.0, 3, 0.2, 12.0)]
    )
    assert squeezed.J < safe_but_poor.J  # an A2 (intra-swarm) violation dominates like an inter-swarm one
    assert (squeezed.violating_scenes, squeezed.intra_violating_scenes, squeezed.min_intra_m) == (0, 1, 12.0)


# --- runner ---------------------------------------------------------------------------------------


def _cfg(seed: int = 3) -> RunConfig:
    names = ("w1", "w2", "w3", "w4", "D_safe2", "m_on")
    return RunConfig(
        names=names,
        base={},
        x0=(0.5,) * len(names),
        popsize=4,
        scenes=2,
        mix="mixed",
        seed=seed,
        max_scene_s=20.0,
    )


def test_short_run_is_reproducible_and_resume_equals_an_uninterrupted_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = _cfg()
    straight, again, split = tmp_path / "straight", tmp_path / "again", tmp_path / "split"
    run_cma(cfg, straight, generations=4, workers=1, progress=False, log=lambda _m: None)
    run_cma(cfg, again, generations=2, workers=2, progress=False, log=lambda _m: None)  # process pool
    run_cma(cfg, split, generations=2, workers=1, progress=False, log=lambda _m: None)  # "interrupted"
    assert len(read_history(split)) == 2
    np.random.seed(12345)  # noqa: NPY002 — whatever happened to the global RNG meanwhile, resume restores it
    run_cma(cfg, split, generations=4, workers=1, resume=True, progress=False, log=lambda _m: None)
    h = history_without_timing(read_history(straight))
    assert len(h) == 4
    assert [r["generation"] for r in h] == [0, 1, 2, 3]
    assert [r["scene_seed"] for r in h] == [3, 4, 5, 6]
    assert history_without_timing(read_history(again)) == h[:2]  # same seed, same history (pool or not)
    assert history_without_timing(read_history(split)) == h
    text = (straight / "params.toml").read_text()
    assert (split / "params.toml").read_text() == text
    for d in (straight, again, split):
        assert (d / "convergence.png").stat().st_size > 10_000
    assert not (tmp_path / "outcmaes").exists()
    assert not list(tmp_path.glob("**/outcmaes*"))
    # params.toml (the CMA-ES mean) and best.toml (the best candidate) reproduce exactly the
    # parameters that were evaluated, the avoidance rule included (they once left the rule out,
    # so `--params` flew the default rule with parameters tuned for the paper's)
    stored, state = load_checkpoint(straight)
    space = cfg.space()
    for name, x in (("params.toml", state.es.result.xfavorite), ("best.toml", state.best_x)):
        loaded = Params().with_overrides(load_params(straight / name).table, source=name)
        assert loaded == space.params(x)
        assert loaded.avoidance.rule == "paper"
    summary = json.loads((straight / "summary.json").read_text())
    assert summary["mean"]["file"] == "params.toml"
    assert summary["best_candidate"]["file"] == "best.toml"
    assert stored == cfg
    assert state.generation == 4
    for rec in read_history(straight):
        assert set(rec["wall"]) >= {"optimizer_s", "evaluation_s", "checkpoint_s", "total_s"}
        assert rec["evaluations"] == 4 * (rec["generation"] + 1)


def test_resume_refuses_a_different_run(tmp_path):
    cfg = _cfg()
    run_cma(cfg, tmp_path, generations=1, workers=1, progress=False, log=lambda _m: None)
    with pytest.raises(ValueError, match="different run"):
        run_cma(_cfg(seed=4), tmp_path, generations=2, workers=1, resume=True, progress=False)


def test_training_never_uses_the_validation_seed(tmp_path):
    cfg = RunConfig(names=("w1",), base={}, x0=(0.5,), seed=VALIDATION_SEED - 1)
    with pytest.raises(ValueError, match="validation seed"):
        run_cma(cfg, tmp_path, generations=5, workers=1, progress=False)


# --- commands -------------------------------------------------------------------------------------


def test_optimize_command_rejects_bad_input(tmp_path, capsys):
    assert main(["optimize", "--optimize", "w1,nope", "--out", str(tmp_path)]) == 2
    assert "cannot optimise 'nope'" in capsys.readouterr().err
    assert main(["optimize", "--popsize", "0", "--out", str(tmp_path)]) == 2
    assert main(["optimize", "--patience", "-1", "--out", str(tmp_path)]) == 2
    assert main(["optimize", "--resume", "--out", str(tmp_path / "none")]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_evaluate_command_rejects_a_missing_params_file(tmp_path, capsys):
    assert main(["evaluate", "--params", str(tmp_path / "missing.toml"), "--scenes", "paper"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["evaluate", "--params", str(tmp_path), "--scenes", "paper"]) == 2  # a folder, no run in it
    assert "not an optimize output folder" in capsys.readouterr().err


def test_evaluate_on_an_optimize_folder_reports_its_mean_and_best_candidate(tmp_path, capsys, monkeypatch):
    small = [capped(s, 10.0) for s in scenes_module.validation_scenes(1, 1)]  # (not 50 + 50 of 100 s)
    monkeypatch.setattr(scenes_module, "validation_scenes", lambda: small)
    out = tmp_path / "run"
    optimize = ["optimize", "--optimize", "weights", "--generations", "1", "--popsize", "4", "--scenes", "2"]
    assert main([*optimize, "--max-scene-s", "10", "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    assert load_params(out / "params.toml").table != load_params(out / "best.toml").table  # (μ = 2)
    capsys.readouterr()
    report = tmp_path / "evaluate.json"
    assert main(["evaluate", "--params", str(out), "--workers", "2", "--json", str(report)]) == 0
    text = capsys.readouterr().out
    rows = text[text.index("-" * 40) :].splitlines()[1:-1]  # the table (between the rule and "wrote …")
    doc = json.loads(report.read_text())
    sets = list(doc["parameters"]["published"]["sets"])
    assert len(sets) == 8  # validation all/single/multi, paper-1..4, paper 1-4
    for key, label, file in (
        ("published", "published", "published"),
        ("mean", "CMA-ES mean (params.toml)", str(out / "params.toml")),
        ("best_candidate", "best candidate (best.toml)", str(out / "best.toml")),
    ):
        assert f"  {label:<28} {file}" in text
        assert sum(f" {label} " in row for row in rows) == len(sets)
        entry = doc["parameters"][key]
        assert (entry["label"], entry["params"]) == (label, file)
        # evaluated together (one stacked pass) as each alone
        alone = json.loads(json.dumps(evaluate(file, "all", 1)))
        assert entry["sets"] == alone["sets"]
        assert entry["scenes"] == alone["scenes"]


def test_optimize_command_end_to_end(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    args = [
        "optimize",
        "--optimize",
        "weights",
        "--generations",
        "2",
        "--popsize",
        "4",
        "--scenes",
        "2",
        "--mix",
        "single",
        "--max-scene-s",
        "20",
        "--workers",
        "1",
        "--seed",
        "7",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "seed 7" in text
    assert (out / "params.toml").exists()
    assert len(read_history(out)) == 2
    # the tuned parameters fly: `simulate --params` takes the file and the run records its values
    # (the scenario's path is absolute: the relative one never existed after the chdir)
    sim = tmp_path / "sim"
    params = ["--params", str(out / "params.toml"), "--no-plots", "--out", str(sim)]
    assert main(["simulate", str(SCENARIOS / "t1.toml"), *params]) == 0
    tuned = load_params(out / "params.toml").table
    assert set(parse_names("weights")) <= set(tuned)  # (so the comparison below is not vacuous)
    flown = read_trajectory(sim / "trajectory.npz").params
    scenario = load_scenario(SCENARIOS / "t1.toml")
    assert flown == scenario.params.with_overrides(tuned)  # every parameter, the rule included
    assert set(tuned) >= set(PARAM_NAMES) - set(RUN_KEYS)  # but the scenario's run length and dt
