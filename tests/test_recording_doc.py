"""docs/recording.md names every field of the run folder's files: each record and message of
states.log (format 2) under its tag, every array of trajectory.npz, every key of metrics.json, every
column of the table export and every property of the MCAP schemas."""

from __future__ import annotations

import io
import re

import msgspec
import numpy as np
import pytest

from tests.helpers import PAPER, REPO
from zenswarm.analysis.metrics import run_metrics
from zenswarm.analysis.outputs import RUN_INFO_KEYS, trajectory_npz
from zenswarm.analysis.recorder import LogHeader, Received, Rejected, Restarted
from zenswarm.engine import simulate
from zenswarm.export.foxglove import METRICS, UAV_STATE
from zenswarm.export.tables import COLUMNS
from zenswarm.messages import Message, UavState
from zenswarm.scenario import load_scenario

DOC = REPO / "docs" / "recording.md"
HEAD = ("v", "run_id", "sender", "seq", "tick", "t")
RECORDS: list[type[msgspec.Struct]] = [LogHeader, Received, Rejected, Restarted, *Message.__args__]  # type: ignore[attr-defined]


def sections() -> dict[str, str]:
    """Heading text → the text under it (up to the next heading of any level)."""
    parts = re.split(r"(?m)^#{2,3} (.+)$", DOC.read_text())
    return {parts[i].strip(): parts[i + 1] for i in range(1, len(parts), 2)}


def table_names(text: str) -> set[str]:
    """The backticked names in the first column of the section's table rows."""
    return set(re.findall(r"(?m)^\| `([^`]+)` \|", text))


def test_every_record_type_has_a_section_with_each_of_its_fields() -> None:
    docs = sections()
    assert table_names(docs["Every message: the common head"]) == set(HEAD)
    missing = {}
    for rec in RECORDS:
        tag = rec.__struct_config__.tag
        assert isinstance(tag, str) and tag in docs, f"docs/recording.md: no section '### {tag}'"
        own = [f for f in rec.__struct_fields__ if not (issubclass(rec, Message.__args__) and f in HEAD)]  # type: ignore[attr-defined]
        lacking = set(own) - table_names(docs[tag])
        if lacking:
            missing[tag] = sorted(lacking)
    assert missing == {}


def test_the_common_head_is_the_head_of_every_message() -> None:
    for rec in Message.__args__:  # type: ignore[attr-defined]
        assert rec.__struct_fields__[: len(HEAD)] == HEAD


@pytest.fixture(scope="module")
def paper_4(tmp_path_factory: pytest.TempPathFactory):
    from tests.helpers import with_t_max

    return simulate(load_scenario(with_t_max(PAPER[3], 5.0, tmp_path_factory.mktemp("sc"))))


def test_every_array_of_trajectory_npz_is_documented(paper_4) -> None:
    with np.load(io.BytesIO(trajectory_npz(paper_4)), allow_pickle=False) as z:
        arrays = set(z.files)
    assert arrays - table_names(sections()["trajectory.npz"]) == set()


def test_every_key_of_metrics_json_is_documented(paper_4) -> None:
    keys = {*run_metrics(paper_4), *RUN_INFO_KEYS, "recording", "realtime"}
    assert keys - table_names(sections()["metrics.json"]) == set()
    per_uav = next(iter(run_metrics(paper_4)["per_uav"].values()))
    row = next(line for line in DOC.read_text().splitlines() if line.startswith("| `per_uav` |"))
    assert {k for k in per_uav if f"`{k}`" not in row} == set()


def test_every_export_column_and_schema_property_is_documented() -> None:
    text = sections()["Exports"]
    named = set(re.findall(r"`([A-Za-z_]+)`", text))
    assert set(COLUMNS) - named == set()
    assert set(UAV_STATE["properties"]) - named == set()
    assert set(METRICS["properties"]) - named - {"t", "tick"} == set()


def test_a_missing_field_is_caught() -> None:
    """The check above can fail: a state section without `vel` misses it."""
    text = sections()["state"].replace("| `vel` |", "| vel |")
    assert "vel" in set(UavState.__struct_fields__) - table_names(text)
