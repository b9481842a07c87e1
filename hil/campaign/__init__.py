"""Robustness campaigns: thousands of closed loops over engine, design, sea and fault spreads, on
dask.distributed (a LocalCluster by default, an existing scheduler when one machine is not enough).

- :mod:`~hil.campaign.spec`: the campaign file (validated), the per-run seeds and draws;
- :mod:`~hil.campaign.runner`: one run, a batch of runs (a task);
- :mod:`~hil.campaign.execute`: the cluster, the batches, the Parquet results, resume;
- :mod:`~hil.campaign.report`: distributions, pass rates (Wilson intervals), sensitivity, worst runs;
- :mod:`~hil.campaign.replay`: one run again, exactly, with its full trace and plots.
"""
