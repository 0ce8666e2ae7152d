"""Evaluation over a process pool: (candidate, scene) blocks stacked into fleets and split by work.

All λ × M (candidate, scene) blocks of a generation are stacked into as few fleets as the parameters
allow (`batch.run_blocks`: one stack per group of equal non-gain parameters, so one stack for a
weights-only run) and split over a spawn process pool by work (`split_blocks`); workers rebuild the
training scenes from their seed (`SceneRef`, `training_scenes`), so only parameters travel. Results
come back in (candidate, scene) order, whatever the number of workers.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from multiprocessing import get_context
from typing import Any

from zenswarm.optimize.batch import BatchStats, block_sizes, run_blocks, structure_key
from zenswarm.optimize.objective import SceneResult, score_trajectories
from zenswarm.optimize.scenes import Scene, capped, make_scenes
from zenswarm.params import Params


@lru_cache(maxsize=8)
def training_scenes(
    seed: int, n_single: int, n_multi: int, max_s: float | None, n_uavs: int | None = None
) -> tuple[Scene, ...]:
    scenes = make_scenes(seed, n_single, n_multi, n_uavs)
    if max_s is None:
        return tuple(scenes)
    return tuple(capped(s, max_s) for s in scenes)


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
    scenes = ref if isinstance(ref, list) else training_scenes(*ref)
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
