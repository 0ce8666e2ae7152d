"""The simulation clock: `python -m zenswarm.sim_clock --scenario F --run-id R --connect ENDPOINT`.

`sim_clock.clock` holds the pure lockstep/realtime state machines; `sim_clock.service` is the
asyncio shell that publishes `Start`, `Tick`s and `Stop` on the bus.
"""
