"""A run in long form: one row per UAV per sample (N × T rows, sample-major, UAVs in canonical
order), the columns of `COLUMNS`. Rows where a UAV has no state (not yet recorded, its swarm has
left, a gap of the recording) are kept with `present` False and NaN values, so every UAV has T rows.
"""

from __future__ import annotations

import io
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from zenswarm.analysis.timeseries import Series, series
from zenswarm.trajectory import Trajectory

COLUMNS: Final[dict[str, str]] = {
    "t_s": "sim time of the sample [s]",
    "tick": "sample index (the tick of the state)",
    "uav": "UAV id",
    "swarm": "swarm label",
    "uav_type": "fixed_wing | quadrotor",
    "present": "the UAV has a state at this sample",
    "x_m": "position, world frame (right-handed, z up) [m]",
    "y_m": "",
    "z_m": "",
    "vx_mps": "velocity, world frame [m/s]",
    "vy_mps": "",
    "vz_mps": "",
    "speed_mps": "|v| [m/s]",
    "turn_rate_radps": "angle between the velocities of the previous and this sample per second [rad/s]",
    "pitch_rad": "flight-path angle atan2(vz, |v_xy|) [rad]",
    "min_inter_m": "distance to the nearest UAV of another swarm [m]",
    "min_intra_m": "distance to the nearest UAV of the same swarm [m]",
    "avoidance_active": "the avoidance rule saw a threat in the decision that led to this sample",
}


def long_table(traj: Trajectory, s: Series | None = None) -> dict[str, NDArray[Any]]:
    """The columns of `COLUMNS` as arrays of N × T rows (see the module docstring)."""
    s = series(traj) if s is None else s
    n_t, n = traj.position.shape[:2]
    pos = traj.position.reshape(-1, 3)
    vel = traj.velocity.reshape(-1, 3)
    return {
        "t_s": np.repeat(traj.t, n),
        "tick": np.repeat(np.arange(n_t, dtype=np.int64), n),
        "uav": np.tile(np.array(traj.ids, dtype=object), n_t),
        "swarm": np.tile(np.array(traj.swarm, dtype=object), n_t),
        "uav_type": np.tile(np.array(traj.uav_type, dtype=object), n_t),
        "present": s.present.reshape(-1),
        "x_m": pos[:, 0],
        "y_m": pos[:, 1],
        "z_m": pos[:, 2],
        "vx_mps": vel[:, 0],
        "vy_mps": vel[:, 1],
        "vz_mps": vel[:, 2],
        "speed_mps": s.speed.reshape(-1),
        "turn_rate_radps": s.turn_rate.reshape(-1),
        "pitch_rad": s.pitch.reshape(-1),
        "min_inter_m": s.min_inter.reshape(-1),
        "min_intra_m": s.min_intra.reshape(-1),
        "avoidance_active": s.avoidance.reshape(-1),
    }


def _frame(traj: Trajectory) -> Any:
    import pandas as pd

    return pd.DataFrame(long_table(traj))


def csv_bytes(traj: Trajectory) -> bytes:
    """The long table as CSV with a header row (needs pandas)."""
    return str(_frame(traj).to_csv(index=False, float_format="%.17g")).encode()


def parquet_bytes(traj: Trajectory) -> bytes:
    """The long table as Parquet, with the scenario and engine in the file's metadata (needs pandas
    and pyarrow)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(_frame(traj), preserve_index=False)
    meta = {**(table.schema.metadata or {}), b"zenswarm.scenario": traj.scenario.encode()}
    meta[b"zenswarm.engine"] = traj.engine.encode()
    buf = io.BytesIO()
    pq.write_table(table.replace_schema_metadata(meta), buf)
    return buf.getvalue()
