"""Print a run's `states.log` as JSON lines: one object per record in file order, with `offset`
(bytes into the file), `record` (the record's tag: log_header, received, state, tick, ...; `loss`
for an unreadable span, with its `bytes` and `records`) and the record's fields by name
(docs/recording.md). Non-finite numbers print as null."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HELP = "print a run's states.log as JSON lines"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", type=Path, metavar="RUN", help="run folder (or its states.log)")
    parser.add_argument(
        "--record", action="append", metavar="TAG", help="only records of this tag (repeatable), e.g. state"
    )


def run(args: argparse.Namespace) -> int:
    import msgspec

    from zenswarm.analysis.recorder import LOG_FILE, Loss, iter_records
    from zenswarm.commands.common import bad_input

    path: Path = args.dir / LOG_FILE if args.dir.is_dir() else args.dir
    wanted = set(args.record) if args.record else None
    enc = msgspec.json.Encoder()
    out = sys.stdout.buffer
    try:
        for offset, rec in iter_records(path):
            if isinstance(rec, Loss):
                line = {"offset": offset, "record": "loss", "bytes": rec.size, "records": rec.records}
            else:
                tag = type(rec).__struct_config__.tag
                line = {"offset": offset, "record": tag, **msgspec.structs.asdict(rec)}
            if wanted is None or line["record"] in wanted:
                out.write(enc.encode(line) + b"\n")
        out.flush()
    except FileNotFoundError:
        return bad_input(f"{path}: no such file (a run of `zenswarm launch` has one; `simulate` does not)")
    except ValueError as exc:
        return bad_input(str(exc))
    except BrokenPipeError:  # `zenswarm dump RUN | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
