"""Monte Carlo fault campaigns over ROVPlant.fmu + ROVController.fmu (``rov-cosim campaign``).

Modules, each importing only those above it:

* :mod:`~cosim.campaign.spec` - the campaign file (TOML): parsing, validation, the per-run draws;
* :mod:`~cosim.campaign.case` - running one case (one draw) through the master and reducing it to a row;
* :mod:`~cosim.campaign.stats` - the statistics of the rows (rates, confusion matrix, delays, families);
* :mod:`~cosim.campaign.plots` - the figures of a campaign (matplotlib, imported when plotting);
* :mod:`~cosim.campaign.executors` - where the cases run: local processes or a Dask cluster;
* :mod:`~cosim.campaign.shipping`, :mod:`~cosim.campaign.worker_plugin` - the FMUs sent to Dask
  workers without a shared file system (the plugin needs ``distributed``);
* :mod:`~cosim.campaign.runner` - the campaign runner: result log, resume, FMU snapshot, summary;
* :mod:`~cosim.campaign.cli` - the ``campaign`` subcommand (registered by :mod:`cosim.cli`).

The names most callers need are importable from here.
"""

from .case import ROW_FIELDS, RunTask, run_one
from .runner import CampaignAbort, ResultLog, run_campaign, write_summary
from .spec import (DESIGN_CAMPAIGN, FAMILY_KINDS, FAULT_KINDS, NOMINAL, REALISTIC_CAMPAIGN, SHIPPED_CAMPAIGN,
                   SHIPPED_CAMPAIGNS, CampaignError, CampaignSpec, Conditions, Family, FaultSpace, RunDraw,
                   draw_run, family_of_draw, load_campaign, parse_campaign)
from .stats import family_stats, summarize, summary_markdown

__all__ = ["CampaignAbort", "CampaignError", "CampaignSpec", "Conditions", "DESIGN_CAMPAIGN", "FAMILY_KINDS",
           "FAULT_KINDS", "Family", "FaultSpace", "NOMINAL", "REALISTIC_CAMPAIGN", "ROW_FIELDS", "ResultLog",
           "RunDraw", "RunTask", "SHIPPED_CAMPAIGN", "SHIPPED_CAMPAIGNS", "draw_run", "family_of_draw",
           "family_stats", "load_campaign", "parse_campaign", "run_campaign", "run_one", "summarize",
           "summary_markdown", "write_summary"]
