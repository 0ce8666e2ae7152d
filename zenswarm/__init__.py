"""zenswarm: self-organizing UAV swarms with inter-swarm CPA collision avoidance.

Layers, lowest first (imports point down only; tests/test_structure.py places every module):

* core — the flight model (`model` with `vectors`, `laws`, `constraints`, `arrival` and the
  avoidance rules `avoidance/`), `bounds`, `params`, `scenario`, `engine`, `trajectory`,
  `messages`, `keys`, `battery`, `files`, `lifecycle`: numpy, msgspec and the standard library
  (no zenoh; the model modules without asyncio);
* transport — `broker_config` (the zenoh config files) and `bus`, the only module that imports zenoh;
* analysis — metrics, fitness, figures, run folders, battery tables;
* services (`agents`, `sim_clock`, `analysis.recorder`, `router`) and, beside them, `optimize`;
* the CLI and the launcher — `cli`, `commands/`, `launch/`, and `conformance` (a rule in every runtime).
"""

__version__ = "0.1.0"
