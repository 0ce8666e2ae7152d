"""A run as an MCAP file (https://mcap.dev) with JSON-encoded, JSON-Schema-typed channels that
Foxglove opens and draws:

* `/uav/{id}/pose`  schema `foxglove.PoseInFrame` (Foxglove's well-known JSON schema), frame
  `world` (right-handed, z up, m), orientation the heading and flight-path angle of the velocity:
  the 3D panel draws each UAV as an arrow along its flight.
* `/uav/{id}/state` schema `zenswarm.UavState`: the state and the per-UAV series of
  `zenswarm.analysis.timeseries` (speed, turn rate, pitch, nearest inter-/intra-swarm distance,
  avoidance active), for the plot panel.
* `/metrics`        schema `zenswarm.Metrics`: per sample, UAVs present, the minimum inter- and
  intra-swarm distance over all pairs, the inter-swarm pairs below d0 and the UAVs avoiding.

One message per UAV per sample with a state (none where the UAV has none), one metrics message
per sample; log and publish time are the sim time in ns from the start, `sequence` the tick. A
metadata record `zenswarm` holds the scenario, engine, safe distance and parameters (JSON).
"""

from __future__ import annotations

import io
import math
from typing import Any, Final

import msgspec
import numpy as np

from zenswarm.analysis.timeseries import Series, series
from zenswarm.trajectory import Trajectory

FRAME: Final = "world"
_VEC3: Final = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in "xyz"},
    "required": ["x", "y", "z"],
}
_NUMBER_OR_NULL: Final = {"type": ["number", "null"]}
POSE_IN_FRAME: Final[dict[str, Any]] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0},
            },
        },
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "title": "foxglove.Pose",
            "properties": {
                "position": {**_VEC3, "title": "foxglove.Vector3"},
                "orientation": {
                    "type": "object",
                    "title": "foxglove.Quaternion",
                    "properties": {k: {"type": "number"} for k in "xyzw"},
                },
            },
        },
    },
}
UAV_STATE: Final[dict[str, Any]] = {
    "title": "zenswarm.UavState",
    "description": "A UAV's state at one sample and its per-UAV series (SI units, world frame, z up)",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "sim time [s]"},
        "tick": {"type": "integer"},
        "uav": {"type": "string"},
        "swarm": {"type": "string"},
        "uav_type": {"type": "string", "enum": ["fixed_wing", "quadrotor"]},
        "position": {**_VEC3, "description": "[m]"},
        "velocity": {**_VEC3, "description": "[m/s]"},
        "goal": {**_VEC3, "description": "the swarm's end point [m]"},
        "speed": {"type": "number", "description": "[m/s]"},
        "turn_rate": {**_NUMBER_OR_NULL, "description": "[rad/s], null at a UAV's first sample"},
        "pitch": {"type": "number", "description": "flight-path angle [rad]"},
        "min_inter": {**_NUMBER_OR_NULL, "description": "nearest UAV of another swarm [m]"},
        "min_intra": {**_NUMBER_OR_NULL, "description": "nearest UAV of the same swarm [m]"},
        "avoidance_active": {"type": "boolean"},
    },
    "required": ["t", "tick", "uav", "swarm", "uav_type", "position", "velocity", "goal"],
}
METRICS: Final[dict[str, Any]] = {
    "title": "zenswarm.Metrics",
    "description": "Swarm-wide figures of one sample",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "sim time [s]"},
        "tick": {"type": "integer"},
        "n_present": {"type": "integer", "description": "UAVs with a state"},
        "min_inter_swarm_m": {**_NUMBER_OR_NULL, "description": "over all inter-swarm pairs [m]"},
        "min_intra_swarm_m": {**_NUMBER_OR_NULL, "description": "over all intra-swarm pairs [m]"},
        "violations": {"type": "integer", "description": "inter-swarm pairs closer than d0"},
        "n_avoiding": {"type": "integer", "description": "UAVs whose avoidance rule saw a threat"},
    },
    "required": ["t", "tick", "n_present"],
}
SCHEMAS: Final = {s["title"]: s for s in (POSE_IN_FRAME, UAV_STATE, METRICS)}


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _min(row: Any) -> float | None:
    finite = row[np.isfinite(row)]
    return float(finite.min()) if finite.size else None


def _vec(v: Any) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def orientation(vel: Any) -> dict[str, float]:
    """The quaternion (x, y, z, w) that turns the frame's x axis onto `vel`: yaw ψ about z, then
    the flight-path angle γ nose-up (a rotation by −γ about the yawed y axis)."""
    psi = math.atan2(float(vel[1]), float(vel[0]))
    gamma = math.atan2(float(vel[2]), math.hypot(float(vel[0]), float(vel[1])))
    cz, sz = math.cos(psi / 2), math.sin(psi / 2)
    cy, sy = math.cos(-gamma / 2), math.sin(-gamma / 2)
    return {"x": -sz * sy, "y": cz * sy, "z": sz * cy, "w": cz * cy}


def _inter_violations(traj: Trajectory) -> np.ndarray[Any, np.dtype[np.int64]]:
    pos = traj.position
    codes = np.unique(np.array(traj.swarm), return_inverse=True)[1]
    inter = np.triu(codes[:, None] != codes[None, :], 1)
    i, j = np.nonzero(inter)
    if len(i) == 0:
        return np.zeros(len(traj.t), dtype=np.int64)
    d = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)
    return np.asarray((d < traj.params.d0).sum(axis=1), dtype=np.int64)


def mcap_bytes(traj: Trajectory, s: Series | None = None) -> bytes:
    """The MCAP file of `traj` (see the module docstring; needs the `mcap` package)."""
    from mcap.writer import Writer

    s = series(traj) if s is None else s
    enc = msgspec.json.Encoder()
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start(profile="", library="zenswarm")
    schema_id = {
        name: writer.register_schema(name, "jsonschema", enc.encode(schema))
        for name, schema in SCHEMAS.items()
    }
    pose_ch, state_ch = {}, {}
    for uav, swarm in zip(traj.ids, traj.swarm, strict=True):
        meta = {"uav": uav, "swarm": swarm}
        pose_ch[uav] = writer.register_channel(
            f"/uav/{uav}/pose", "json", schema_id["foxglove.PoseInFrame"], meta
        )
        state_ch[uav] = writer.register_channel(
            f"/uav/{uav}/state", "json", schema_id["zenswarm.UavState"], meta
        )
    metrics_ch = writer.register_channel("/metrics", "json", schema_id["zenswarm.Metrics"])
    writer.add_metadata(
        "zenswarm",
        {
            "scenario": traj.scenario,
            "engine": traj.engine,
            "safe_distance_m": repr(traj.params.d0),
            "params_json": msgspec.json.encode(traj.params).decode(),
        },
    )
    violations = _inter_violations(traj)
    for k, t in enumerate(traj.t.tolist()):
        ns = round(t * 1e9)
        stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
        for n, uav in enumerate(traj.ids):
            if not s.present[k, n]:
                continue
            p, v = traj.position[k, n], traj.velocity[k, n]
            pose = {
                "timestamp": stamp,
                "frame_id": FRAME,
                "pose": {"position": _vec(p), "orientation": orientation(v)},
            }
            writer.add_message(pose_ch[uav], ns, enc.encode(pose), ns, k)
            state = {
                "t": t,
                "tick": k,
                "uav": uav,
                "swarm": traj.swarm[n],
                "uav_type": traj.uav_type[n],
                "position": _vec(p),
                "velocity": _vec(v),
                "goal": _vec(traj.target[n]),
                "speed": float(s.speed[k, n]),
                "turn_rate": _num(s.turn_rate[k, n]),
                "pitch": float(s.pitch[k, n]),
                "min_inter": _num(s.min_inter[k, n]),
                "min_intra": _num(s.min_intra[k, n]),
                "avoidance_active": bool(s.avoidance[k, n]),
            }
            writer.add_message(state_ch[uav], ns, enc.encode(state), ns, k)
        here = s.present[k]
        metrics = {
            "t": t,
            "tick": k,
            "n_present": int(here.sum()),
            "min_inter_swarm_m": _min(s.min_inter[k]),
            "min_intra_swarm_m": _min(s.min_intra[k]),
            "violations": int(violations[k]),
            "n_avoiding": int(s.avoidance[k].sum()),
        }
        writer.add_message(metrics_ch, ns, enc.encode(metrics), ns, k)
    writer.finish()  # type: ignore[no-untyped-call]
    return buf.getvalue()
