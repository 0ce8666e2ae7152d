"""zenswarm: self-organizing UAV swarms with inter-swarm CPA collision avoidance.

Layers (dependency rules, enforced by ruff's banned-api rule and tests/test_structure.py):

* pure core — `model` (the flight model), `params`, `scenario`, `engine`, `trajectory`,
  `messages`, `keys`: numpy, msgspec and the standard library only (no asyncio, no zenoh);
* the transport seam — `bus`, the only module that imports zenoh;
* shells — `commands/` (the CLI), and the service packages `agents`, `sim_clock`, `analysis`.
"""

__version__ = "0.1.0"
