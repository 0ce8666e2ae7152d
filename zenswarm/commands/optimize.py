"""Optimise model parameters with CMA-ES on seeded training scenes (docs/spec/model.md §4.3, plus avoidance).

Writes DIR/params.toml (usable as `zenswarm simulate --params`), history.jsonl (one JSON record per
generation), convergence.png, summary.json and checkpoint.pkl (for `--resume`).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

HELP = "optimise parameters with CMA-ES (checkpointed; --resume continues)"
OUTPUTS = (
    "manifest.json",
    "params.toml",
    "best.toml",
    "history.jsonl",
    "convergence.png",
    "summary.json",
    "checkpoint.pkl",
)
"""What an optimisation writes into --out: a folder holding any of them holds an earlier run."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--params", type=Path, metavar="START", help="TOML of §7 overrides: fixed values and x0"
    )
    parser.add_argument(
        "--optimize",
        default="default",
        metavar="NAMES",
        help="comma-separated names, or groups weights (w1..w4, docs/spec/model.md §4.3), "
        "relative (w1..w3, w4 fixed: "
        "the weights are scale-invariant), avoidance, default "
        "(default: w1,w2,w3,k_cpa,d_sep,D_safe2,tau_h,m_on,m_off,sin_min)",
    )
    parser.add_argument("--generations", type=int, default=100, metavar="G", help="generation budget")
    parser.add_argument("--popsize", type=int, default=8, metavar="L", help="CMA-ES λ")
    parser.add_argument("--scenes", type=int, default=12, metavar="M", help="training scenes per generation")
    parser.add_argument(
        "--mix",
        choices=["single", "multi", "mixed"],
        default="mixed",
        help="scene kinds: single-swarm §4.3, multi-swarm encounters, or half each (default mixed)",
    )
    parser.add_argument("--sigma0", type=float, default=0.3, help="initial step size in x units")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="W", help="processes")
    parser.add_argument(
        "--max-scene-s",
        type=float,
        default=None,
        metavar="T",
        help="cap each training scene at T seconds (quick runs; default: the scene's own length)",
    )
    parser.add_argument(
        "--patience",
        type=int,
        default=20,
        metavar="P",
        help="stop after P generations without a better best J (docs/spec/model.md §4.3); "
        "0 = run the whole budget",
    )
    parser.add_argument("--seed", type=int, default=1, metavar="S", help="base seed (generation g uses S+g)")
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="output folder (refused if it holds a run)"
    )
    parser.add_argument("--resume", action="store_true", help="continue the run in DIR from its checkpoint")
    from zenswarm.commands.common import add_force_argument

    add_force_argument(parser, OUTPUTS)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from zenswarm.commands.common import RunManifest, bad_input, claim_out
    from zenswarm.manifest import MANIFEST_FILE
    from zenswarm.optimize.checkpoint import CHECKPOINT, ResumeError
    from zenswarm.optimize.config import RunConfig, default_x0, fixed_params
    from zenswarm.optimize.runner import run as run_cma
    from zenswarm.optimize.space import Space, parse_names
    from zenswarm.params import ParamsError, load_params

    for key in ("generations", "popsize", "scenes", "workers"):
        if getattr(args, key) < 1:
            return bad_input(f"--{key} must be >= 1, got {getattr(args, key)}")
    if args.popsize < 2:
        return bad_input("--popsize must be >= 2")
    if not 0 < args.sigma0 <= 1:
        return bad_input(f"--sigma0 must be in (0, 1], got {args.sigma0}")
    if args.max_scene_s is not None and args.max_scene_s <= 0:
        return bad_input(f"--max-scene-s must be > 0, got {args.max_scene_s}")
    if args.seed < 0:
        return bad_input(f"--seed must be >= 0, got {args.seed}")
    if args.patience < 0:
        return bad_input(f"--patience must be >= 0, got {args.patience}")
    try:
        start = load_params(args.params) if args.params else None
        base = dict(start.table) if start else {}
        fixed = fixed_params(base, str(args.params))
        names = parse_names(args.optimize, fixed)
        space = Space(names, fixed)
    except (ValueError, ParamsError) as exc:
        return bad_input(str(exc))
    cfg = RunConfig(
        names=names,
        base=base,
        x0=default_x0(space, base),
        sigma0=args.sigma0,
        popsize=args.popsize,
        scenes=args.scenes,
        mix=args.mix,
        seed=args.seed,
        start_source=str(args.params) if args.params else "published",
        max_scene_s=args.max_scene_s,
        patience=args.patience,
    )
    if args.resume and args.force:
        return bad_input("give --resume (continue the run in --out) or --force (replace it), not both")
    out = args.out if args.resume else claim_out(args.out, args.out, force=args.force, outputs=OUTPUTS)
    if out is None:
        return 2
    fresh = not args.resume
    manifest = None
    earlier = (out / MANIFEST_FILE).read_bytes() if (out / MANIFEST_FILE).is_file() else None
    if fresh or (out / CHECKPOINT).is_file():  # (else the resume is refused below)
        manifest = RunManifest(
            args,
            out,
            parameters={"optimize": list(cfg.names), "base": base, "x0": list(cfg.x0), "sigma0": cfg.sigma0},
            seeds={"seed": cfg.seed},
            inputs=[args.params],
            extra={
                "resume": args.resume,
                "generations": args.generations,
                "popsize": cfg.popsize,
                "scenes": cfg.scenes,
                "mix": cfg.mix,
                "patience": cfg.patience,
                "max_scene_s": cfg.max_scene_s,
                "workers": args.workers,
            },
        )
    try:
        summary = run_cma(
            cfg,
            out,
            generations=args.generations,
            workers=args.workers,
            resume=args.resume,
            progress=not args.no_progress,
        )
    except (ResumeError, ValueError) as exc:
        if manifest is not None:  # refused before it started: the folder is left as it was
            if earlier is None:
                (out / MANIFEST_FILE).unlink(missing_ok=True)
            else:
                (out / MANIFEST_FILE).write_bytes(earlier)
        return bad_input(str(exc))
    except BaseException:
        if manifest is not None:
            manifest.finish("interrupted")
        raise
    if manifest is not None:
        manifest.finish("ok", stop=summary.get("stop"))
    return 0
