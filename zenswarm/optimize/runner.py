"""pycma's ask/tell loop, owned here: seeded, quiet (no files from cma), checkpointed, resumable.

Generation g: `es.ask()` → λ points x (clipped and decoded by `Space`) → all λ × M (candidate, scene)
blocks of the generation's M scenes (seed `base_seed + g`, `scenes.make_scenes`) are stacked into as
few fleets as the parameters allow (`batch.run_blocks`: one stack per group of equal non-gain
parameters, so one stack for a weights-only run) and split over a spawn process pool by work
(`split_blocks`); workers rebuild the scenes from their seed, so only parameters travel →
`es.tell(x, −J)` (J of `objective.summarize`, maximised). After every generation the run directory
gets `checkpoint.pkl` (the pickled `es`, numpy's global RNG state — pycma samples from it — and the
history) and `history.jsonl`; `resume` continues from the checkpoint and gives the same history and
parameters as an uninterrupted run, with any number of workers.

Stops at the generation budget, when σ < 1e-3, or after 20 (`patience`) generations without improving
the best J. Every generation sees new scenes, so the best J is noisy: one easy generation can set a
record that ends the run 20 generations later; `patience = 0` runs the whole budget.
The final parameters are CMA-ES's distribution mean (`es.result.xfavorite`), the usual estimate
under noise (every generation sees new scenes); the best single candidate is kept in the history.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import statistics
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from zenswarm.files import atomic_write
from zenswarm.optimize.batch import BatchStats, block_sizes, run_blocks, structure_key
from zenswarm.optimize.objective import SceneResult, score_trajectories, summarize
from zenswarm.optimize.scenes import VALIDATION_SEED, Scene, make_scenes, split_mix
from zenswarm.optimize.space import BOUNDS, Space
from zenswarm.params import PAPER_METHOD, Params, merge_tables, params_toml

CHECKPOINT = "checkpoint.pkl"
HISTORY = "history.jsonl"
PARAMS_FILE = "params.toml"
BEST_FILE = "best.toml"
SUMMARY = "summary.json"
SIGMA_STOP = 1e-3
PATIENCE = 20
TIMING_KEYS = ("wall", "work")
"""History keys that depend on the machine or the worker count, not on the seed (ignored in comparisons)."""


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


# --- evaluation (runs in the worker processes) ----------------------------------------------------


@lru_cache(maxsize=8)
def _scenes(
    seed: int, n_single: int, n_multi: int, max_s: float | None, n_uavs: int | None = None
) -> tuple[Scene, ...]:
    scenes = make_scenes(seed, n_single, n_multi, n_uavs)
    if max_s is None:
        return tuple(scenes)
    return tuple(capped(s, max_s) for s in scenes)


def capped(scene: Scene, max_s: float) -> Scene:
    """`scene` with its run length cut to at most `max_s` seconds."""
    sc = scene.scenario
    if sc.params.t_max <= max_s:
        return scene
    p = sc.params.with_overrides({"t_max": max_s}, source=sc.name)
    return Scene(scene.kind, scene.index, scene.seed, sc.with_params(p))


@dataclass(slots=True)
class TaskResult:
    """Per-block results of one task, and the work it did (simulation and scoring wall time [s])."""

    results: list[SceneResult]
    stats: BatchStats = field(default_factory=BatchStats)
    score_s: float = 0.0


SceneRef = tuple[int, int, int, float | None, int | None]
"""(seed, n_single, n_multi, max_scene_s, n_uavs): a generation's training scenes, rebuilt (cached) in a
worker, so only parameters travel to the processes."""
Work = tuple[list[Params], SceneRef | list[Scene], list[tuple[int, int]]]
"""A task: candidate params, the scenes, and the (candidate, scene) blocks to fly."""


def fly_blocks(blocks: list[tuple[Params, Scene]]) -> TaskResult:
    """Fly (params, scene) blocks stacked (`batch.run_blocks`), score them (`score_trajectories`)."""
    stats = BatchStats()
    trajs = run_blocks([(s.scenario, p) for p, s in blocks], stats)
    t0 = time.perf_counter()
    results = score_trajectories(trajs, [s.kind for _, s in blocks])  # = score_trajectory of each
    return TaskResult(results, stats, time.perf_counter() - t0)


def _work_task(work: Work) -> TaskResult:
    cands, ref, pairs = work
    scenes = ref if isinstance(ref, list) else _scenes(*ref)
    return fly_blocks([(cands[c], scenes[s]) for c, s in pairs])


def evaluate_scenes(params: Params, scenes: list[Scene] | tuple[Scene, ...]) -> TaskResult:
    """Fly `scenes` stacked with `params` and score each, in this process."""
    return fly_blocks([(params, s) for s in scenes])


@contextmanager
def worker_pool(workers: int) -> Iterator[Executor | None]:
    """A spawn-context process pool of `workers` (None for in-process evaluation when workers ≤ 1).

    Children get OPENBLAS_NUM_THREADS=1 (nothing here uses BLAS; idle BLAS threads only cost).
    """
    if workers <= 1:
        yield None
        return
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        yield pool


def _map(pool: Executor | None, fn: Callable[[Any], TaskResult], tasks: list[Any]) -> list[TaskResult]:
    if pool is None:
        return [fn(t) for t in tasks]
    return list(pool.map(fn, tasks))


def split_blocks(
    cands: list[Params], scenes: list[Scene] | tuple[Scene, ...], pairs: list[tuple[int, int]], chunks: int
) -> list[list[tuple[int, int]]]:
    """Partition (candidate, scene) blocks into ≤ `chunks` parts of about equal work (UAVs × steps).

    Blocks that can share a stack (`batch.structure_key`) are kept together where possible: with at least
    2·chunks groups whole groups are dealt out (longest first), otherwise every group is split over
    all parts, so each part flies few, large stacks.
    """
    chunks = max(1, min(chunks, len(pairs)))
    load = {cs: float(block_sizes([(scenes[cs[1]].scenario, cands[cs[0]])])[0]) for cs in pairs}
    groups: dict[Params, list[tuple[int, int]]] = {}
    for cs in pairs:
        groups.setdefault(structure_key(cands[cs[0]]), []).append(cs)
    parts: list[list[tuple[int, int]]] = [[] for _ in range(chunks)]
    weight = [0.0] * chunks
    units = (
        list(groups.values())
        if len(groups) >= 2 * chunks
        else [[cs] for grp in groups.values() for cs in grp]
    )
    units.sort(key=lambda u: -sum(load[cs] for cs in u))
    for u in units:
        lightest = weight.index(min(weight))
        parts[lightest].extend(u)
        weight[lightest] += sum(load[cs] for cs in u)
    return [sorted(pt) for pt in parts if pt]


def evaluate_grid(
    cands: list[Params],
    scenes: list[Scene] | tuple[Scene, ...],
    pool: Executor | None,
    chunks: int,
    ref: SceneRef | None = None,
) -> tuple[list[list[SceneResult]], BatchStats, float]:
    """Every candidate on every scene, as stacked blocks over `chunks` tasks.

    Returns the results per candidate (in scene order), the merged work and the scoring time.
    `ref` lets workers rebuild the scenes from their seed instead of receiving them.
    """
    pairs = [(c, s) for c in range(len(cands)) for s in range(len(scenes))]
    parts = split_blocks(cands, scenes, pairs, chunks)
    src: SceneRef | list[Scene] = ref if ref is not None else list(scenes)
    outs = _map(pool, _work_task, [(cands, src, pt) for pt in parts])
    by: dict[tuple[int, int], SceneResult] = {}
    stats = BatchStats()
    score_s = 0.0
    for pt, out in zip(parts, outs, strict=True):
        by.update(zip(pt, out.results, strict=True))
        stats.add(out.stats)
        score_s += out.score_s
    return [[by[(c, s)] for s in range(len(scenes))] for c in range(len(cands))], stats, score_s


def evaluate_many(params: Params, scenes: list[Scene], pool: Executor | None, chunks: int = 1) -> TaskResult:
    """`scenes` with `params` in `chunks` stacked batches (balanced by UAV·steps); results in scene order."""
    res, stats, score_s = evaluate_grid([params], scenes, pool, chunks)
    return TaskResult(res[0], stats, score_s)


def evaluate_blocks(blocks: list[tuple[Params, Scene]], pool: Executor | None, chunks: int = 1) -> TaskResult:
    """(params, scene) blocks with their own params, stacked where possible; results in block order."""
    cands: list[Params] = []
    index: dict[Params, int] = {}
    for p, _ in blocks:
        if p not in index:
            index[p] = len(cands)
            cands.append(p)
    pairs = [(index[p], b) for b, (p, _) in enumerate(blocks)]
    scenes = [s for _, s in blocks]
    parts = split_blocks(cands, scenes, pairs, chunks)
    outs = _map(pool, _work_task, [(cands, scenes, pt) for pt in parts])
    by: dict[int, SceneResult] = {}
    merged = TaskResult([])
    for pt, out in zip(parts, outs, strict=True):
        by.update({b: r for (_, b), r in zip(pt, out.results, strict=True)})
        merged.stats.add(out.stats)
        merged.score_s += out.score_s
    merged.results = [by[b] for b in range(len(blocks))]
    return merged


# --- the loop ---------------------------------------------------------------------------------------


class ResumeError(ValueError):
    """A checkpoint is missing or does not match the requested run."""


def cma_options(cfg: RunConfig) -> dict[str, Any]:
    """pycma options: seeded, quiet, no files; its own termination criteria off (ours apply)."""
    return {
        "seed": cfg.seed + 1,  # pycma treats 0 as "seed from time"
        "popsize": cfg.popsize,
        "verb_log": 0,
        "verbose": -9,
        "verb_disp": 0,
        "tolfun": 0,
        "tolfunhist": 0,
        "tolx": 0,
        "tolflatfitness": 10**9,
        "tolstagnation": 10**9,
        "maxiter": 10**9,
    }


@dataclass(slots=True)
class _State:
    es: Any
    generation: int
    history: list[dict[str, Any]]
    best_J: float = -math.inf
    best_gen: int = -1
    best_x: list[float] = field(default_factory=list)
    stop: str | None = None


def _save(out: Path, cfg: RunConfig, st: _State) -> None:
    blob = {
        "version": 1,
        "config": asdict(cfg),
        "es": st.es,
        "np_random_state": np.random.get_state(),  # noqa: NPY002 — pycma samples from it
        "state": {
            k: getattr(st, k) for k in ("generation", "history", "best_J", "best_gen", "best_x", "stop")
        },
    }
    atomic_write(out / CHECKPOINT, pickle.dumps(blob, protocol=pickle.HIGHEST_PROTOCOL))
    text = "".join(json.dumps(h, sort_keys=True) + "\n" for h in st.history)
    atomic_write(out / HISTORY, text.encode())


def load_checkpoint(out: Path) -> tuple[RunConfig, _State]:
    """The run's config and state; restores numpy's global RNG (pycma samples from it)."""
    path = out / CHECKPOINT
    if not path.exists():
        raise ResumeError(f"{path}: no checkpoint to resume from")
    blob = pickle.loads(path.read_bytes())
    c = blob["config"]
    cfg = RunConfig(**{**c, "names": tuple(c["names"]), "x0": tuple(c["x0"])})
    np.random.set_state(blob["np_random_state"])  # noqa: NPY002
    return cfg, _State(es=blob["es"], **blob["state"])


def _named(space: Space, x: Any) -> dict[str, float]:
    return {k: float(v) for k, v in space.decode(x).items()}


def run(
    cfg: RunConfig,
    out: Path,
    *,
    generations: int,
    workers: int = 2,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run (or resume) the optimisation into `out`; returns the summary written to summary.json."""
    import cma
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    if resume:
        stored, st = load_checkpoint(out)
        if stored != cfg:
            raise ResumeError(f"{out / CHECKPOINT}: the checkpoint is of a different run ({stored})")
    else:
        if cfg.seed <= VALIDATION_SEED < cfg.seed + generations:
            raise ValueError(
                f"seeds {cfg.seed}..{cfg.seed + generations - 1} would train on the validation seed"
            )
        es = cma.CMAEvolutionStrategy(list(cfg.x0), cfg.sigma0, cma_options(cfg))
        st = _State(es=es, generation=0, history=[])
    space = cfg.space()
    n_single, n_multi = split_mix(cfg.scenes, cfg.mix)
    log(
        f"optimize: {space.dim} parameters ({', '.join(cfg.names)}), popsize {cfg.popsize}, "
        f"{cfg.scenes} scenes/generation ({n_single} single + {n_multi} multi), seed {cfg.seed} "
        f"(generation g trains on scene seed {cfg.seed}+g), workers {workers}, start {cfg.start_source}"
    )
    if resume:
        log(f"resuming at generation {st.generation} (stop: {st.stop})")
    es = st.es
    evaluations = st.history[-1]["evaluations"] if st.history else 0
    with (
        worker_pool(workers) as pool,
        tqdm(
            total=generations,
            initial=min(st.generation, generations),
            unit="gen",
            disable=not progress,
            leave=False,
        ) as bar,
    ):
        while st.stop is None and st.generation < generations:
            g = st.generation
            t0 = time.perf_counter()
            xs = es.ask()
            cand = [space.params(x) for x in xs]
            t1 = time.perf_counter()
            ref = (cfg.seed + g, n_single, n_multi, cfg.max_scene_s, cfg.n_uavs)
            per_cand, work, score_s = evaluate_grid(cand, _scenes(*ref), pool, workers, ref)
            t2 = time.perf_counter()
            sums = [summarize(r) for r in per_cand]
            js = [s.J for s in sums]
            es.tell(xs, [-j for j in js])
            t3 = time.perf_counter()
            evaluations += len(xs)
            b = int(np.argmax(js))
            if js[b] > st.best_J:
                st.best_J, st.best_gen, st.best_x = js[b], g, [float(v) for v in xs[b]]
            st.generation = g + 1
            sigma = float(es.sigma)
            if sigma < SIGMA_STOP:
                st.stop = f"sigma {sigma:.2e} < {SIGMA_STOP}"
            elif cfg.patience and g - st.best_gen >= cfg.patience:
                st.stop = f"no improvement in {cfg.patience} generations"
            elif es.stop():
                st.stop = f"cma: {dict(es.stop())}"
            rec = {
                "generation": g,
                "scene_seed": cfg.seed + g,
                "best": js[b],
                "median": statistics.median(js),
                "best_F": sums[b].F_mean,
                "median_F": statistics.median(s.F_mean for s in sums),
                "best_violating_scenes": sums[b].violating_scenes,
                "best_min_inter_m": None if math.isinf(sums[b].min_inter_m) else sums[b].min_inter_m,
                "sigma": sigma,
                "best_params": _named(space, xs[b]),
                "mean_params": _named(space, es.mean),
                "best_ever": st.best_J,
                "best_ever_generation": st.best_gen,
                "evaluations": evaluations,
                "simulations": evaluations * cfg.scenes,
                "agent_steps": work.agent_steps,
                "stop": st.stop,
                "work": {"decide_calls": work.calls, "stacks": work.stacks, "uavs": work.uavs},
                "wall": {},
            }
            st.history.append(rec)
            t4 = time.perf_counter()
            _save(out, cfg, st)
            t5 = time.perf_counter()
            rec["wall"] = {
                "optimizer_s": (t1 - t0) + (t3 - t2) + (t4 - t3),
                "evaluation_s": t2 - t1,
                "worker_sim_s": work.wall_s,
                "worker_cpu_s": work.cpu_s,
                "worker_score_s": score_s,
                "checkpoint_s": t5 - t4,
                "total_s": t5 - t0,
            }
            _save(out, cfg, st)
            bar.update(1)
            bar.set_postfix_str(f"gen {g} best {js[b]:.4f} median {rec['median']:.4f} σ {sigma:.3f}")
    summary = finish(cfg, st, out)
    log(
        f"generation {st.generation}: best J {st.best_J:.4f} (generation {st.best_gen}), "
        f"stop: {st.stop or 'generation budget'}; wrote {out / PARAMS_FILE}"
    )
    return summary


def final_values(cfg: RunConfig, st: _State) -> dict[str, float]:
    """The optimised values written to params.toml: the decoded CMA-ES mean (xfavorite)."""
    return _named(cfg.space(), st.es.result.xfavorite)


def finish(cfg: RunConfig, st: _State, out: Path) -> dict[str, Any]:
    """Write params.toml (the CMA-ES mean), best.toml (the best candidate flown), summary.json and
    convergence.png for the current state.

    Both parameter files hold every parameter, the avoidance rule included, so `--params` of
    either reproduces exactly the parameters that were evaluated.
    """
    space = cfg.space()
    mean = space.params(st.es.result.xfavorite)
    run = f"seed {cfg.seed}, {cfg.scenes} {cfg.mix} scenes/generation, popsize {cfg.popsize}"
    what = f"# optimised: {', '.join(cfg.names)}; start {cfg.start_source}"
    atomic_write(
        out / PARAMS_FILE,
        params_toml(
            mean,
            [
                f"zenswarm optimize: the CMA-ES distribution mean after {st.generation} generations ({run}).",
                what.removeprefix("# "),
                f"The best single candidate flown is in {BEST_FILE}. Use with `zenswarm simulate --params`.",
            ],
        ).encode(),
    )
    best: dict[str, Any] | None = None
    if st.best_x:
        best_params = space.params(st.best_x)
        atomic_write(
            out / BEST_FILE,
            params_toml(
                best_params,
                [
                    f"zenswarm optimize: the best candidate flown, J {st.best_J:.6g} in generation "
                    f"{st.best_gen} ({run}).",
                    what.removeprefix("# "),
                    f"The CMA-ES mean is in {PARAMS_FILE}. Use with `zenswarm simulate --params`.",
                ],
            ).encode(),
        )
        best = {
            "J": st.best_J,
            "generation": st.best_gen,
            "file": BEST_FILE,
            "params": _named(space, st.best_x),
        }
    wall = [h["wall"] for h in st.history if h.get("wall")]
    total = sum(w["total_s"] for w in wall)
    summary = {
        "config": asdict(cfg),
        "generations": st.generation,
        "stop": st.stop,
        "mean": {"file": PARAMS_FILE, "params": final_values(cfg, st)},
        "best_candidate": best,
        "evaluations": st.history[-1]["evaluations"] if st.history else 0,
        "wall_s": total,
        "optimizer_share": sum(w["optimizer_s"] for w in wall) / total if total else None,
    }
    atomic_write(out / SUMMARY, (json.dumps(summary, indent=2, sort_keys=True) + "\n").encode())
    if st.history:
        from zenswarm.optimize.convergence import plot_convergence

        plot_convergence(
            st.history,
            cfg.names,
            out / "convergence.png",
            start=_named(space, cfg.x0),
            w4=None if "w4" in cfg.names else space.base.w4,
            rule=space.base.avoidance.rule,
        )
    return summary


def history_without_timing(history: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """History records without machine-dependent fields, for comparing runs."""
    return [{k: v for k, v in h.items() if k not in TIMING_KEYS} for h in history]


def read_history(out: Path) -> list[dict[str, Any]]:
    """The records of `out/history.jsonl`."""
    return [json.loads(line) for line in (out / HISTORY).read_text().splitlines() if line.strip()]


def default_x0(space: Space, start: dict[str, Any] | None) -> tuple[float, ...]:
    """x0: 0.5 in every coordinate (§4.3), or the encoding of START's values where it sets them."""
    if not start:
        return tuple(0.5 for _ in space.names)
    x = space.encode(start)
    return tuple(float(x[i]) if n in start else 0.5 for i, n in enumerate(space.names))


__all__ = ["BOUNDS", "RunConfig", "evaluate_many", "evaluate_scenes", "run"]
