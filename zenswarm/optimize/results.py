"""The outputs of a run: params.toml (the decoded CMA-ES mean), best.toml (the best candidate flown),
summary.json and convergence.png, rewritten from the current state after the loop (`finish`)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from zenswarm.files import atomic_write
from zenswarm.optimize.checkpoint import RunState
from zenswarm.optimize.config import RunConfig
from zenswarm.optimize.space import Space
from zenswarm.params import params_toml

PARAMS_FILE = "params.toml"
BEST_FILE = "best.toml"
SUMMARY = "summary.json"
RUN_PARAMS: dict[str, tuple[str, str]] = {
    "mean": (PARAMS_FILE, f"CMA-ES mean ({PARAMS_FILE})"),
    "best_candidate": (BEST_FILE, f"best candidate ({BEST_FILE})"),
}
"""A run's two parameter files by their summary.json key: (file name, label in `zenswarm evaluate`)."""


def named_values(space: Space, x: Any) -> dict[str, float]:
    """The decoded values of point `x`, as plain floats (JSON)."""
    return {k: float(v) for k, v in space.decode(x).items()}


def final_values(cfg: RunConfig, st: RunState) -> dict[str, float]:
    """The optimised values written to params.toml: the decoded CMA-ES mean (xfavorite)."""
    return named_values(cfg.space(), st.es.result.xfavorite)


def finish(cfg: RunConfig, st: RunState, out: Path) -> dict[str, Any]:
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
            "params": named_values(space, st.best_x),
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
            start=named_values(space, cfg.x0),
            w4=None if "w4" in cfg.names else space.base.w4,
            rule=space.base.avoidance.rule,
        )
    return summary
