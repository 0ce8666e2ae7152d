"""pycma's ask/tell loop, owned here: seeded, quiet (no files from cma), checkpointed, resumable.

Generation g: `es.ask()` → λ points x (clipped and decoded by `Space`) → all λ × M (candidate, scene)
blocks of the generation's M scenes (seed `base_seed + g`, `scenes.make_scenes`) flown stacked over
the process pool (`parallel.evaluate_grid`) → `es.tell(x, −J)` (J of `objective.summarize`,
maximised). After every generation the run directory gets the checkpoint and history
(`checkpoint.save_checkpoint`); `resume` continues from the checkpoint and gives the same history and
parameters as an uninterrupted run, with any number of workers. At the end `results.finish` writes
params.toml, best.toml, summary.json and convergence.png.

Stops at the generation budget, when σ < 1e-3, or after 20 (`patience`) generations without improving
the best J. Every generation sees new scenes, so the best J is noisy: one easy generation can set a
record that ends the run 20 generations later; `patience = 0` runs the whole budget.
The final parameters are CMA-ES's distribution mean (`es.result.xfavorite`), the usual estimate
under noise (every generation sees new scenes); the best single candidate is kept in the history.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from zenswarm.optimize.checkpoint import (
    CHECKPOINT,
    CheckpointWriter,
    ResumeError,
    RunState,
    load_checkpoint,
    save_checkpoint,
)
from zenswarm.optimize.config import RunConfig
from zenswarm.optimize.objective import summarize
from zenswarm.optimize.parallel import evaluate_grid, training_scenes, worker_pool
from zenswarm.optimize.results import PARAMS_FILE, finish, named_values
from zenswarm.optimize.scenes import VALIDATION_SEED, split_mix

CMA_UNUSED_IMPORTS = ("scipy.stats", "matplotlib.pyplot")
"""What `import cma` imports for features this loop never calls: scipy.stats for its surrogate fitness
models' Kendall tau (it falls back to its own) and pyplot for `cma.plot`; ≈ 1 CPU-second together."""


@contextmanager
def _without_unused_cma_imports() -> Iterator[None]:
    """While `import cma` runs, the `CMA_UNUSED_IMPORTS` not yet imported read as missing."""
    blocked = [m for m in CMA_UNUSED_IMPORTS if m not in sys.modules]
    for m in blocked:
        sys.modules[m] = None  # type: ignore[assignment]  # what the import system reads as "not installed"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma warns that cma.plot is unavailable
            yield
    finally:
        for m in blocked:
            if sys.modules.get(m, 0) is None:
                del sys.modules[m]


SIGMA_STOP = 1e-3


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
    with _without_unused_cma_imports():
        import cma

    from zenswarm.progress import Progress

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
        st = RunState(es=es, generation=0, history=[])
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
        Progress(
            generations,
            label="optimize",
            unit="generations",
            done=min(st.generation, generations),
            enabled=progress,
        ) as bar,
        CheckpointWriter(out) as writer,
    ):
        while st.stop is None and st.generation < generations:
            g = st.generation
            t0 = time.perf_counter()
            xs = es.ask()
            cand = [space.params(x) for x in xs]
            t1 = time.perf_counter()
            ref = (cfg.seed + g, n_single, n_multi, cfg.max_scene_s, cfg.n_uavs)
            per_cand, work, score_s = evaluate_grid(cand, training_scenes(*ref), pool, workers, ref)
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
                "best_params": named_values(space, xs[b]),
                "mean_params": named_values(space, es.mean),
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
            writer.save(cfg, st)  # this generation's timing is in the next checkpoint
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
            bar.describe(f"gen {g} best {js[b]:.4f} median {rec['median']:.4f} σ {sigma:.3f}")
            bar.update(1)
        writer.wait()
        save_checkpoint(out, cfg, st)  # the last generation with its timing
        bar.finish()  # (patience may stop it before the budget)
        bar.phase("writing outputs")
        summary = finish(cfg, st, out)
    log(
        f"generation {st.generation}: best J {st.best_J:.4f} (generation {st.best_gen}), "
        f"stop: {st.stop or 'generation budget'}; wrote {out / PARAMS_FILE}"
    )
    return summary
