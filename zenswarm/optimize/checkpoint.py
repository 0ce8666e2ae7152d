"""Checkpoint and resume: after every generation the run directory gets `checkpoint.pkl` (the
pickled `es`, numpy's global RNG state — pycma samples from it — and the history) and `history.jsonl`,
both written atomically (`CheckpointWriter`: in the background while the next generation flies);
`load_checkpoint` restores both, so a resumed run gives the same history and parameters as an
uninterrupted one."""

from __future__ import annotations

import json
import math
import pickle
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from zenswarm.files import atomic_write
from zenswarm.optimize.config import RunConfig

CHECKPOINT = "checkpoint.pkl"
HISTORY = "history.jsonl"
TIMING_KEYS = ("wall", "work")
"""History keys that depend on the machine or the worker count, not on the seed (ignored in comparisons)."""


class ResumeError(ValueError):
    """A checkpoint is missing or does not match the requested run."""


@dataclass(slots=True)
class RunState:
    """The loop's state between generations (what a checkpoint holds besides the config)."""

    es: Any
    generation: int
    history: list[dict[str, Any]]
    best_J: float = -math.inf
    best_gen: int = -1
    best_x: list[float] = field(default_factory=list)
    stop: str | None = None


def save_checkpoint(out: Path, cfg: RunConfig, st: RunState) -> None:
    """Write `out/checkpoint.pkl` and `out/history.jsonl` for `st` (each atomically)."""
    for name, data in checkpoint_files(cfg, st):
        atomic_write(out / name, data)


def checkpoint_files(cfg: RunConfig, st: RunState) -> list[tuple[str, bytes]]:
    """The contents of `CHECKPOINT` and `HISTORY` for `st`: (file name, bytes)."""
    blob = {
        "version": 1,
        "config": asdict(cfg),
        "es": st.es,
        "np_random_state": np.random.get_state(),  # noqa: NPY002 — pycma samples from it
        "state": {
            k: getattr(st, k) for k in ("generation", "history", "best_J", "best_gen", "best_x", "stop")
        },
    }
    text = "".join(json.dumps(h, sort_keys=True) + "\n" for h in st.history)
    return [(CHECKPOINT, pickle.dumps(blob, protocol=pickle.HIGHEST_PROTOCOL)), (HISTORY, text.encode())]


class CheckpointWriter:
    """Checkpoints written in the background: `save` serialises the state at once (what a resume
    sees is the state at that call) and writes the files (atomically, fsynced) in a thread while the
    caller goes on; `wait` waits for the last write and raises its error, if any."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def save(self, cfg: RunConfig, st: RunState) -> None:
        files = checkpoint_files(cfg, st)
        self.wait()
        self._thread = threading.Thread(target=self._write, args=(files,), name="checkpoint", daemon=True)
        self._thread.start()

    def _write(self, files: list[tuple[str, bytes]]) -> None:
        try:
            for name, data in files:
                atomic_write(self.out / name, data)
        except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread by `wait`
            self._error = exc

    def __enter__(self) -> CheckpointWriter:
        return self

    def __exit__(self, kind: object, *_: object) -> None:
        if kind is None:
            self.wait()
        elif self._thread is not None:  # on an error, let the last write finish; keep that error
            self._thread.join()

    def wait(self) -> None:
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._error is not None:
            error, self._error = self._error, None
            raise error


def load_checkpoint(out: Path) -> tuple[RunConfig, RunState]:
    """The run's config and state; restores numpy's global RNG (pycma samples from it)."""
    path = out / CHECKPOINT
    if not path.exists():
        raise ResumeError(f"{path}: no checkpoint to resume from")
    blob = pickle.loads(path.read_bytes())
    c = blob["config"]
    cfg = RunConfig(**{**c, "names": tuple(c["names"]), "x0": tuple(c["x0"])})
    np.random.set_state(blob["np_random_state"])  # noqa: NPY002
    return cfg, RunState(es=blob["es"], **blob["state"])


def history_without_timing(history: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """History records without machine-dependent fields, for comparing runs."""
    return [{k: v for k, v in h.items() if k not in TIMING_KEYS} for h in history]


def read_history(out: Path) -> list[dict[str, Any]]:
    """The records of `out/history.jsonl`."""
    return [json.loads(line) for line in (out / HISTORY).read_text().splitlines() if line.strip()]
