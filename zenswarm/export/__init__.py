"""Exports of a run for other tools: a long-form table (CSV, Parquet; `tables`) and an MCAP file
with typed channels that Foxglove opens (`foxglove`). Pure writers over a `Trajectory`; the
optional packages (mcap, pyarrow, pandas: `pip install 'zenswarm[export]'`) are imported on call.
"""
