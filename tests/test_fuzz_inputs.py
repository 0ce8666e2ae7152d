"""File fuzzing of every input loader: scenario, `--params` and sweep files.

Thousands of files of each (4,000 scenario, 3,000 params and 2,000 sweep files) mutated from the
shipped ones with a seeded RNG (byte flips, truncations, values replaced by NaN, inf, -1, 1e308,
huge strings, wrong types, deleted and doubled lines): each load succeeds or raises the loader's
own error with a one-line message; nothing else escapes and nothing hangs (a per-case timer).
"""

from __future__ import annotations

import math
import random
import re
import signal
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType

import msgspec
import pytest

from zenswarm.bounds import LIMIT, MAX_STEPS, name_problem
from zenswarm.params import ParamOverrides, Params, ParamsError, load_params
from zenswarm.scenario import Scenario, ScenarioError, load_scenario
from zenswarm.sweep.plan import SweepError, load_sweep

ROOT = Path(__file__).resolve().parents[1]
SEED = 20240605
CASE_TIMEOUT_S = 5.0

BAD_VALUES = [
    "nan", "-nan", "inf", "-inf", "+inf", "-1", "-1.0", "0", "0.0", "1e308", "-1e308", "1e-300",
    "5e-324", "18446744073709551616", "-9223372036854775808", "9223372036854775807", "1e7",
    "true", "false", '""', '"x"', '"' + "a" * 10_000 + '"', '"../../etc"', '"a/b"', '"\\u0000"',
    '" "', '"."', '".hidden"', "[]", "[1.0]", "[nan, nan, nan]", "[inf, 0.0, 0.0]", "[1e308, 0, 0]",
    '["a", "b", "c"]', "{}", "{ rule = 1 }", "{ rule = \"vo\", b_on = inf }", "1979-05-27T07:32:00Z",
    '"paper"', '"vo"', '"nope"', "[[1.0]]",
]  # fmt: skip

_ASSIGN = re.compile(rb"(?m)^(\s*[\w\".-]+\s*=\s*)([^\n#]*)")
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def mutate(raw: bytes, rng: random.Random, depth: int = 0) -> bytes:
    """One random mutation of `raw` (sometimes two stacked)."""
    kind = rng.randrange(8 if depth == 0 else 7)
    data = bytearray(raw)
    if kind == 0 and data:  # byte flips
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return bytes(data)
    if kind == 1:  # truncation
        return bytes(data[: rng.randrange(len(data) + 1)])
    if kind in (2, 3):  # a whole value replaced
        matches = list(_ASSIGN.finditer(raw))
        if matches:
            m = rng.choice(matches)
            return raw[: m.start(2)] + rng.choice(BAD_VALUES).encode() + raw[m.end(2) :]
    if kind == 4:  # one number replaced (inside arrays too)
        matches = list(_NUMBER.finditer(raw))
        if matches:
            m = rng.choice(matches)
            bad = rng.choice([v for v in BAD_VALUES if not v.startswith(("[", "{"))])
            return raw[: m.start()] + bad.encode() + raw[m.end() :]
    lines = raw.split(b"\n")
    if kind == 5 and lines:  # a line deleted
        del lines[rng.randrange(len(lines))]
        return b"\n".join(lines)
    if kind == 6 and lines:  # a line doubled (duplicate keys, tables)
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
        return b"\n".join(lines)
    if depth > 0:  # nothing to mutate (an empty file): a stray key instead
        return raw + b"\nzz = " + rng.choice(BAD_VALUES).encode()
    return mutate(mutate(raw, rng, 1), rng, 1)  # two mutations stacked


def _numbers(value: object) -> Iterator[float]:
    if isinstance(value, bool | str) or value is None:
        return
    if isinstance(value, int | float):
        yield float(value)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _numbers(v)
    elif isinstance(value, list | tuple):
        for v in value:
            yield from _numbers(v)
    elif hasattr(value, "__struct_fields__"):
        yield from _numbers(msgspec.structs.asdict(value))  # type: ignore[arg-type]


def sane(loaded: object) -> str | None:
    """What is wrong with a loaded value (a number not finite or beyond `LIMIT`, an unsafe name,
    too many steps), or None."""
    if isinstance(loaded, Scenario):
        numbers = [*_numbers(loaded.params), *_numbers(loaded.comm)]
        numbers += [c for u in loaded.uavs for c in (*u.position, *u.velocity, *u.target)]
        names = [loaded.name, *loaded.ids, *loaded.labels]
        if loaded.params.max_steps > MAX_STEPS:
            return f"{loaded.params.max_steps} steps"
    elif isinstance(loaded, ParamOverrides):
        numbers = list(_numbers(Params().with_overrides(loaded.table)))
        names = []
    else:
        return None
    bad = [x for x in numbers if not math.isfinite(x) or abs(x) > LIMIT]
    if bad:
        return f"the numbers {bad}"
    unsafe = [n for n in names if name_problem(n)]
    return f"the names {unsafe}" if unsafe else None


class CaseTimeout(Exception):
    pass


def _alarm(_sig: int, _frame: FrameType | None) -> None:
    raise CaseTimeout


def fuzz(
    loader: Callable[[Path], object],
    error: type[Exception],
    seeds: list[bytes],
    cases: int,
    where: Path,
    rng: random.Random,
) -> Counter[str]:
    """Run `cases` mutated files through `loader`; the outcome counts, failures named in the assert."""
    outcomes: Counter[str] = Counter()
    failures: list[str] = []
    previous = signal.signal(signal.SIGALRM, _alarm)
    try:
        for n in range(cases):
            data = mutate(rng.choice(seeds), rng)
            path = where / f"case{n % 4}.toml"
            path.write_bytes(data)
            signal.setitimer(signal.ITIMER_REAL, CASE_TIMEOUT_S)
            try:
                loaded = loader(path)
                problem = sane(loaded)
                if problem:
                    failures.append(f"case {n}: accepted {problem}: {data[:300]!r}")
            except error as exc:
                text = str(exc)
                if "\n" in text or not text:
                    failures.append(f"case {n}: multi-line or empty message {text!r}")
                outcomes["error"] += 1
            except CaseTimeout:
                failures.append(f"case {n}: no answer in {CASE_TIMEOUT_S} s: {data[:300]!r}")
            except Exception as exc:  # noqa: BLE001 (that is the test)
                failures.append(f"case {n}: {type(exc).__name__}: {exc} for {data[:300]!r}")
            else:
                outcomes["ok"] += 1
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
    finally:
        signal.signal(signal.SIGALRM, previous)
    assert not failures, "\n".join(failures[:20])
    return outcomes


def _shipped(*patterns: str) -> list[bytes]:
    return [p.read_bytes() for pattern in patterns for p in sorted(ROOT.glob(pattern))]


@pytest.fixture
def rng() -> random.Random:
    return random.Random(SEED)


def test_fuzz_scenario_files(tmp_path: Path, rng: random.Random) -> None:
    seeds = _shipped("scenarios/*.toml")
    start = time.perf_counter()
    outcomes = fuzz(load_scenario, ScenarioError, seeds, 4000, tmp_path, rng)
    print(f"scenario files: {dict(outcomes)} in {time.perf_counter() - start:.1f} s")
    assert outcomes["error"] > 0 and outcomes["ok"] > 0


def test_fuzz_params_files(tmp_path: Path, rng: random.Random) -> None:
    seeds = _shipped("zenswarm/optimize/*.toml")
    start = time.perf_counter()
    outcomes = fuzz(load_params, ParamsError, seeds, 3000, tmp_path, rng)
    print(f"params files: {dict(outcomes)} in {time.perf_counter() - start:.1f} s")
    assert outcomes["error"] > 0 and outcomes["ok"] > 0


def test_fuzz_sweep_files(tmp_path: Path, rng: random.Random) -> None:
    # the shipped sweeps, their scenario paths made absolute (the mutants live in tmp_path) and
    # their batteries cut to 1 encounter; and each of them once more on the small t1 alone, so
    # that most cases load in milliseconds (a case expands every scene of its plan)
    seeds = []
    for raw in _shipped("scenarios/sweeps/*.toml"):
        text = re.sub(r"count = \d+", "count = 1", raw.decode().replace('"../', f'"{ROOT}/scenarios/'))
        seeds.append(text.encode())
        seeds += [text.replace(f"{ROOT}/scenarios/paper-?.toml", f"{ROOT}/scenarios/t1.toml").encode()] * 3
    start = time.perf_counter()
    outcomes = fuzz(load_sweep, SweepError, seeds, 2000, tmp_path, rng)
    print(f"sweep files: {dict(outcomes)} in {time.perf_counter() - start:.1f} s")
    assert outcomes["error"] > 0 and outcomes["ok"] > 0
