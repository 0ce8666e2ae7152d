"""UAV processes: `python -m zenswarm.agents --scenario F --uav-id ID --run-id R --connect ENDPOINT`.

`zenswarm.agents.logic` is the pure decision logic; `zenswarm.agents.uav` is the asyncio shell around it.
"""
