"""UAV processes: `python -m agents --scenario F --uav-id ID --run-id R --connect ENDPOINT`.

`agents.logic` is the pure decision logic; `agents.uav` is the asyncio shell around it.
"""
