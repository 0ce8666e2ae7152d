"""Every sample names its format and schema in its zenoh encoding, so any zenoh subscriber can
tell what it receives: `application/msgpack;zenswarm/{tag}/{SCHEMA_VERSION}`.

The bus test runs zenoh's stock example subscriber (`stock_z_sub.py`, no zenswarm code) beside a
real lockstep launch and reads the encoding of every sample it printed."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import ROOT, child_env
from tests.helpers import SYNTHETIC, with_t_max
from zenswarm.messages import (
    DECODER,
    SCHEMA_VERSION,
    Joined,
    Left,
    Metrics,
    Start,
    Stop,
    Tick,
    UavState,
    UavStats,
    encode,
    wire_encoding,
)

HEAD = ("r", "uav1", 3, 7, 0.7)
EXAMPLES = [
    UavState(SCHEMA_VERSION, *HEAD, "A", "fixed_wing", (1.0, 2.0, 3.0), (5.0, 0.0, 0.0), (9.0, 9.0, 9.0)),
    Tick(SCHEMA_VERSION, *HEAD, "lockstep", 6),
    Start(SCHEMA_VERSION, *HEAD, "lockstep", 0.1, 10.0, ["uav1"], 0.0),
    Stop(SCHEMA_VERSION, *HEAD, "t_max"),
    Joined(SCHEMA_VERSION, *HEAD, "A"),
    Left(SCHEMA_VERSION, *HEAD, "A", "arrived"),
    Metrics(SCHEMA_VERSION, *HEAD, 6, 15.5, None, 0, 0),
    UavStats(SCHEMA_VERSION, *HEAD, 10, 0, {}, 0),
]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_each_message_type_names_its_format_and_schema(msg: object) -> None:
    payload = encode(msg)  # type: ignore[arg-type]
    tag = msg.__struct_config__.tag  # type: ignore[attr-defined]
    assert wire_encoding(payload) == f"application/msgpack;zenswarm/{tag}/{SCHEMA_VERSION}"
    assert DECODER.decode(payload) == msg  # the payload itself is unchanged msgpack


def test_a_long_array_or_a_foreign_payload_gets_the_bare_format() -> None:
    long = msgspec.msgpack.encode(["state", *range(20)])  # array16 head
    assert long[0] == 0xDC
    assert wire_encoding(long) == "application/msgpack;zenswarm/state/1"
    for foreign in (
        b"",
        b"\x90",
        b"hello",
        msgspec.msgpack.encode(["nope", 1]),
        msgspec.msgpack.encode({"a": 1}),
    ):
        assert wire_encoding(foreign) == "application/msgpack"


@given(st.binary(max_size=64))
def test_any_bytes_get_an_encoding_without_raising(data: bytes) -> None:
    assert wire_encoding(data).startswith("application/msgpack")


LINE = re.compile(
    r">> \[Subscriber\] Received (?:SampleKind\.)?PUT \('([^']+)': encoding '([^']*)', (\d+) bytes\)"
)


@pytest.mark.zenoh
def test_a_stock_zenoh_subscriber_reads_the_encoding_of_every_sample(router: str, tmp_path: Path) -> None:
    scenario = with_t_max(SYNTHETIC[0], 1.0, tmp_path)
    sub = subprocess.Popen(
        [sys.executable, str(ROOT / "tests" / "stock_z_sub.py"), "-e", router, "-k", "zenswarm/v1/**"],
        env=child_env(),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert sub.stdout is not None
        for line in sub.stdout:  # (blocks until the subscriber has declared, or exited)
            if line.startswith("Press CTRL-C"):
                break
        launch = subprocess.run(
            [
                sys.executable,
                "-m",
                "zenswarm.cli",
                "launch",
                str(scenario),
                "--out",
                str(tmp_path / "run"),
                "--no-plots",
                "--connect",
                router,
                "--insecure",
                "--run-id",
                "enc",
            ],
            env=child_env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert launch.returncode == 0, launch.stderr
    finally:
        sub.send_signal(signal.SIGINT)
        out, _ = sub.communicate(timeout=20)
    (tmp_path / "z_sub.txt").write_text(out)
    samples = [m.groups() for m in map(LINE.fullmatch, out.splitlines()) if m]
    by_kind = Counter(key.split("/")[3] for key, _, _ in samples)
    assert samples, out[-2000:]
    assert by_kind["state"] >= 2 * 11 and by_kind["clock"] >= 10 and by_kind["control"] >= 3, by_kind
    wrong = [(k, e) for k, e, _ in samples if not re.fullmatch(r"application/msgpack;zenswarm/[a-z_]+/1", e)]
    assert wrong == []
    expected = {"state": "state", "clock": "tick", "metrics": "metrics", "stats": "uav_stats"}
    for key, enc, _ in samples:
        kind = key.split("/")[3]
        if kind in expected:
            assert enc == f"application/msgpack;zenswarm/{expected[kind]}/1", key
