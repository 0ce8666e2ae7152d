"""`zenswarm export` and `zenswarm dump`: a recorded run read back by the tools that other people use
(the `mcap` reader, pandas), every state of the recording accounted for; bad input is one line."""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

import msgspec
import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader

from tests.helpers import PAPER, with_t_max
from zenswarm import keys
from zenswarm.analysis.outputs import write_outputs
from zenswarm.analysis.recorder import (
    LOG_FILE,
    LogWriter,
    Received,
    encode_header,
    header_of,
    read_log,
    trajectory_from_log,
)
from zenswarm.analysis.timeseries import replay, series
from zenswarm.cli import main
from zenswarm.engine import simulate
from zenswarm.export.foxglove import SCHEMAS
from zenswarm.export.tables import COLUMNS
from zenswarm.messages import SCHEMA_VERSION, Tick, UavState, encode
from zenswarm.scenario import load_scenario
from zenswarm.trajectory import Trajectory

RUN = "r-export"
GAP = range(40, 45)
"""Ticks the synthetic recording leaves out (a gap, as a realtime run may have)."""


def recorded_run(tmp_path: Path, t_max: float = 30.0) -> tuple[Path, Trajectory, list[UavState]]:
    """paper-1 flown by the engine and written as a recorder would (states, ticks, batches), with
    the ticks of `GAP` missing and one duplicate state (the first one wins); the recorded states."""
    sc = load_scenario(with_t_max(PAPER[0], t_max, tmp_path))
    traj = simulate(sc)
    folder = tmp_path / "run"
    folder.mkdir()
    writer = LogWriter(folder / LOG_FILE)
    writer.append(encode_header(header_of(sc, RUN, "lockstep")))
    states: list[UavState] = []
    for k in range(len(traj.t)):
        writer.append(msgspec.msgpack.encode(Received(wall=100.0 + k)))
        if k in GAP:
            continue
        for n, u in enumerate(sc.uavs):
            if not np.isfinite(traj.position[k, n, 0]):
                continue
            s = UavState(
                v=SCHEMA_VERSION,
                run_id=RUN,
                sender=u.id,
                seq=k,
                tick=k,
                t=float(traj.t[k]),
                swarm=u.swarm,
                uav_type=u.uav_type,
                pos=tuple(traj.position[k, n].tolist()),  # type: ignore[arg-type]
                vel=tuple(traj.velocity[k, n].tolist()),  # type: ignore[arg-type]
                goal=u.target,
            )
            states.append(s)
            writer.append(encode(s))
        tick = Tick(SCHEMA_VERSION, RUN, keys.CLOCK_ID, k, k + 1, float(traj.t[k]), "lockstep", len(sc.uavs))
        writer.append(encode(tick))
    dup = msgspec.structs.replace(states[0], pos=(0.0, 0.0, 0.0))
    writer.append(encode(dup))
    writer.close()
    return folder, traj, states


def mcap_messages(path: Path) -> list[tuple[str, str, str, dict[str, object]]]:
    """(topic, schema name, schema encoding, message) of every message, read with the mcap reader."""
    with path.open("rb") as fh:
        reader = make_reader(fh)
        return [
            (ch.topic, sch.name, sch.encoding, json.loads(msg.data))
            for sch, ch, msg in reader.iter_messages()
            if sch is not None
        ]


def test_an_mcap_export_holds_every_recorded_state_on_typed_channels(tmp_path: Path, capsys) -> None:
    folder, _traj, states = recorded_run(tmp_path)
    assert main(["export", str(folder), "--format", "mcap"]) == 0
    assert "from states.log" in capsys.readouterr().out
    got = mcap_messages(folder / "states.mcap")
    by_topic = Counter((topic, name, enc) for topic, name, enc, _m in got)
    expected = Counter(s.sender for s in states)
    for uav, count in expected.items():
        assert by_topic[(f"/uav/{uav}/state", "zenswarm.UavState", "jsonschema")] == count
        assert by_topic[(f"/uav/{uav}/pose", "foxglove.PoseInFrame", "jsonschema")] == count
    n_samples = len(trajectory_from_log(folder / LOG_FILE).t)
    assert by_topic[("/metrics", "zenswarm.Metrics", "jsonschema")] == n_samples
    assert sum(by_topic.values()) == 2 * len(states) + n_samples
    # every state exactly as recorded (the first of its tick and UAV), nothing from the gap
    recorded = {(s.sender, s.tick): s for s in states}
    exported = {(m["uav"], m["tick"]): m for topic, _n, _e, m in got if topic.endswith("/state")}
    assert exported.keys() == recorded.keys()
    for key, s in recorded.items():
        m = exported[key]
        assert (m["position"], m["velocity"], m["t"]) == (
            dict(zip("xyz", s.pos, strict=True)),
            dict(zip("xyz", s.vel, strict=True)),
            s.t,
        )
    assert not any(tick in GAP for _uav, tick in exported)
    # each message validates against its channel's schema (required fields present, types right)
    for _topic, name, _e, m in got:
        assert set(SCHEMAS[name].get("required", [])) <= set(m)
    with (folder / "states.mcap").open("rb") as fh:
        schemas = {s.name: json.loads(s.data) for s in make_reader(fh).get_summary().schemas.values()}
    assert schemas == SCHEMAS


def test_a_pose_points_along_the_velocity(tmp_path: Path) -> None:
    folder, traj, _states = recorded_run(tmp_path, t_max=5.0)
    assert main(["export", str(folder), "--format", "mcap", "--out", str(tmp_path / "x.mcap")]) == 0
    for topic, _n, _e, m in mcap_messages(tmp_path / "x.mcap"):
        if topic == "/uav/uav1/pose" and m["timestamp"] == {"sec": 2, "nsec": 0}:
            q = m["pose"]["orientation"]  # type: ignore[index]
            x, y, z, w = (q[c] for c in "xyzw")
            # the frame's x axis rotated by q
            fwd = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
            vel = traj.velocity[20, 0]
            assert np.allclose(fwd, vel / np.linalg.norm(vel), atol=1e-12)
            return
    raise AssertionError("no pose of uav1 at t = 2 s")


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_a_table_export_loads_in_pandas_with_one_row_per_uav_per_sample(tmp_path: Path, fmt: str) -> None:
    folder, _traj, states = recorded_run(tmp_path)
    assert main(["export", str(folder), "--format", fmt]) == 0
    path = folder / f"states.{fmt}"
    df = pd.read_csv(path) if fmt == "csv" else pd.read_parquet(path)
    traj = trajectory_from_log(folder / LOG_FILE)
    n_t, n = traj.position.shape[:2]
    assert df.shape == (n * n_t, len(COLUMNS)) and list(df.columns) == list(COLUMNS)
    assert df.groupby("uav").size().to_dict() == dict.fromkeys(traj.ids, n_t)
    assert int(df["present"].sum()) == len(states)
    row = df[(df.uav == "uav2") & (df.tick == 17)].iloc[0]
    assert [row.x_m, row.y_m, row.z_m] == traj.position[17, 1].tolist()
    assert df[df.tick.isin(GAP)].present.sum() == 0 and df[df.tick.isin(GAP)].x_m.isna().all()
    s = series(traj)
    assert np.array_equal(df.min_inter_m.to_numpy(), s.min_inter.reshape(-1), equal_nan=True)


def test_a_simulate_folder_exports_from_its_trajectory(tmp_path: Path, capsys) -> None:
    sc = load_scenario(with_t_max(PAPER[3], 10.0, tmp_path))
    traj = simulate(sc)
    write_outputs(traj, tmp_path / "sim", plots=False)
    assert main(["export", str(tmp_path / "sim"), "--format", "csv"]) == 0
    assert "from trajectory.npz" in capsys.readouterr().out
    df = pd.read_csv(tmp_path / "sim" / "states.csv")
    assert len(df) == len(traj.ids) * len(traj.t)


def test_a_missing_extra_names_the_install_command(tmp_path: Path, monkeypatch, capsys) -> None:
    folder, _traj, _states = recorded_run(tmp_path, t_max=2.0)
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert main(["export", str(folder), "--format", "parquet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'zenswarm[export]'" in err and "pyarrow" in err
    assert not (folder / "states.parquet").exists()


def test_export_of_a_folder_that_is_no_run_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["export", str(tmp_path), "--format", "csv"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(tmp_path) in err and "states.log" in err
    (tmp_path / LOG_FILE).write_bytes(b"ZSWLOG2\n")  # a recording without its header
    assert main(["export", str(tmp_path), "--format", "csv"]) == 2
    err = capsys.readouterr().err
    assert err == f"zenswarm: error: {tmp_path / LOG_FILE}: no header record\n"
    (tmp_path / "trajectory.npz").write_bytes(b"not an npz")
    (tmp_path / LOG_FILE).unlink()
    assert main(["export", str(tmp_path), "--format", "csv"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trajectory.npz: unreadable" in err


def test_dump_prints_every_record_as_json_lines(tmp_path: Path, capsys) -> None:
    folder, _traj, states = recorded_run(tmp_path, t_max=6.0)
    data = bytearray((folder / LOG_FILE).read_bytes())
    at = data.find(encode(states[5]))
    data[at + 20] ^= 0xFF  # a corrupt record: dumped as a loss
    (folder / LOG_FILE).write_bytes(bytes(data))
    assert main(["dump", str(folder)]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines[0]["record"] == "log_header" and lines[0]["run_id"] == RUN and lines[0]["offset"] == 8
    log = read_log(folder / LOG_FILE)
    kinds = Counter(x["record"] for x in lines)
    assert (
        kinds["state"] == sum(isinstance(m, UavState) for m in log.messages) == len(states)
    )  # one corrupt, one duplicate
    assert kinds["loss"] == len(log.losses) == 1
    assert kinds["received"] == len(_traj.t)
    first = next(x for x in lines if x["record"] == "state")
    assert set(first) == {"offset", "record", *UavState.__struct_fields__}
    assert main(["dump", str(folder), "--record", "tick"]) == 0
    ticks = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert {x["record"] for x in ticks} == {"tick"} and len(ticks) == sum(
        isinstance(m, Tick) for m in log.messages
    )


def test_dump_of_a_folder_without_a_recording_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["dump", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "states.log" in err
    (tmp_path / LOG_FILE).write_bytes(b"not a log")
    assert main(["dump", str(tmp_path)]) == 2
    assert "not a zenswarm recording" in capsys.readouterr().err


ONE_SWARM = """
name = "one-swarm"
t_max = 20.0
[params]
avoidance = "paper"
[[swarm]]
label = "A"
uav_type = "fixed_wing"
target = [500.0, 0.0, 0.0]
[[swarm.uav]]
id = "uav1"
position = [0.0, 0.0, 0.0]
velocity = [5.0, 0.0, 0.0]
[[swarm.uav]]
id = "uav2"
position = [0.0, 10.0, 0.0]
velocity = [5.0, 0.0, 0.0]
"""


def test_avoidance_is_never_active_without_another_swarm_and_active_in_an_encounter(tmp_path: Path) -> None:
    one = tmp_path / "one.toml"
    one.write_text(ONE_SWARM)
    single = simulate(load_scenario(one))
    assert len(single.t) > 100 and not series(single).avoidance.any()
    head_on = series(simulate(load_scenario(with_t_max(PAPER[0], 60.0, tmp_path))))
    assert head_on.avoidance.any() and not head_on.avoidance[:50].any()
    # the rule looks only at other-swarm UAVs within D_safe2 (150 m) of the decision's state
    active = head_on.avoidance[1:]
    assert (head_on.min_inter[:-1][active] < 150.0).all()


@pytest.mark.parametrize("scenario", [PAPER[0], PAPER[3]], ids=["paper-1", "paper-4"])
def test_the_avoidance_replay_makes_the_runs_own_decisions(tmp_path: Path, scenario: Path) -> None:
    """Under perfect links, replaying decide on the recorded states gives the recorded next
    velocities bit for bit, so the avoidance flags are the run's own (latches included)."""
    traj = simulate(load_scenario(with_t_max(scenario, 60.0, tmp_path)))
    steps = 0
    for k, g, d in replay(traj):
        assert np.array_equal(d.vel, traj.velocity[k + 1, g]), f"sample {k + 1}"
        steps += 1
    assert steps == len(traj.t) - 1
