"""Robustness campaigns: thousands of closed loops over engine, design, sea and fault spreads, on
dask.distributed (a LocalCluster by default, an existing scheduler when one machine is not enough).

- :mod:`~hil.campaign.spec`: the campaign file (validated), the per-run seeds and draws;
- :mod:`~hil.campaign.runner`: one run, a batch of runs (a task);
- :mod:`~hil.campaign.execute`: the cluster, the batches, the Parquet results, resume;
- :mod:`~hil.campaign.report`: distributions, pass rates (Wilson intervals), sensitivity, worst runs;
- :mod:`~hil.campaign.replay`: one run again, exactly, with its full trace and plots.
"""

from hil.campaign.draws import CampaignError, parse_run_id, run_id, run_seed, variant_values
from hil.campaign.execute import Outcome, load_campaign, prepare, run_campaign
from hil.campaign.replay import Replay, replay
from hil.campaign.report import write_report
from hil.campaign.results import done_ids, read_results, result_schema, write_batch

__all__ = ["CampaignError", "Outcome", "Replay", "done_ids", "load_campaign", "parse_run_id", "prepare",
           "read_results", "replay", "result_schema", "run_campaign", "run_id", "run_seed", "variant_values",
           "write_batch", "write_report"]
