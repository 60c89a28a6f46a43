"""``rov-cosim campaign`` (also ``python -m cosim.campaign``): parse the arguments, run the campaign
(:func:`cosim.campaign.runner.run_campaign`), print the summary; see the runner for the output
directory.  :mod:`cosim.cli` registers this command; this module does not import it back."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .runner import CAMPAIGN_FIGURES, run_campaign
from .spec import SHIPPED_CAMPAIGN, SHIPPED_CAMPAIGNS, CampaignError, load_campaign

__all__ = ["HELP", "EPILOG", "add_arguments", "add_parser", "command", "main"]

HELP = "run a Monte Carlo fault campaign and write FDI statistics"

EPILOG = f"""\
The campaign file (TOML) gives a seed, the number of runs and the ranges the runs draw from;
the shipped one ({SHIPPED_CAMPAIGN.name}) is used when FILE is "shipped".  Each run's parameters
depend only on (seed, run index).  Results go to DIR/runs.jsonl as runs finish; --resume skips the
runs already there.  See docs/campaign.md.

examples:
  rov-cosim campaign shipped --out results/campaign
  rov-cosim campaign realistic --out results/campaign-realistic
  rov-cosim campaign my.toml --workers 8 --out results/my
  rov-cosim campaign my.toml --scheduler tcp://10.0.0.5:8786 --out /shared/results/my
  rov-cosim campaign my.toml --scheduler tcp://10.0.0.5:8786 --ship-fmus --out results/my
  rov-cosim campaign my.toml --out results/my --resume
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help='campaign TOML file, or "shipped", "design", "realistic" or "dvl" for '
                                                'the shipped campaigns (cosim/data/campaign*.toml)')
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("results/campaign"),
                   help="output directory (default: %(default)s)")
    p.add_argument("--workers", metavar="N", type=int, default=None,
                   help="local worker processes (default: all cores this process may use)")
    p.add_argument("--scheduler", metavar="ADDR", default=None,
                   help="run on a Dask distributed cluster at ADDR (e.g. tcp://host:8786); needs dask[distributed]")
    p.add_argument("--ship-fmus", action="store_true",
                   help="with --scheduler: send the FMUs to every worker through the scheduler (workers that "
                        "cannot read DIR/fmus, no shared file system)")
    p.add_argument("--resume", action="store_true",
                   help="continue the campaign in DIR, skipping the runs already recorded")
    p.add_argument("--runs", metavar="N", type=int, default=None,
                   help="override the number of runs in the file (same draws for the runs they share)")
    p.add_argument("--fmus", metavar="DIR", type=Path, default=None,
                   help="directory holding ROVPlant.fmu and ROVController.fmu (default: as `run`)")
    p.add_argument("--plant", metavar="FMU", type=Path, default=None,
                   help="plant FMU (default: simulation.plant of the file, else ROVPlant.fmu found as `run` finds "
                        "it: build/, else the installed copy)")
    p.add_argument("--controller", metavar="FMU", type=Path, default=None,
                   help="controller FMU (default: simulation.controller, else ROVController.fmu as for --plant)")
    p.add_argument("--backend", choices=["auto", "compiled", "python"], default="auto",
                   help="stepping loop: the compiled one when it builds (auto), or Python")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``campaign`` on an argparse subparsers object; the parser's ``func`` runs it."""
    p = subparsers.add_parser("campaign", help=HELP, description=HELP, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=command)
    return p


def command(args: argparse.Namespace) -> int:
    """Runs the parsed ``campaign`` command; returns the exit code."""
    try:
        path = SHIPPED_CAMPAIGNS.get(args.file, Path(args.file))
        spec = load_campaign(path)
        if args.runs is not None:
            if args.runs < 1:
                raise CampaignError(f"--runs must be >= 1, got {args.runs}")
            from dataclasses import replace
            spec = replace(spec, runs=args.runs)
        if args.workers is not None and args.workers < 1:
            raise CampaignError(f"--workers must be >= 1, got {args.workers}")
        summary = run_campaign(spec, args.out, workers=args.workers, scheduler=args.scheduler,
                               resume=args.resume, backend=args.backend,
                               progress=not (args.no_progress or getattr(args, "quiet", False)),
                               plots=not args.no_plots, plant=args.plant, controller=args.controller,
                               fmu_dir=args.fmus, ship_fmus=args.ship_fmus)
    except CampaignError as exc:
        print(f"rov-cosim campaign: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rov-cosim campaign: interrupted; finished runs are in {args.out / 'runs.jsonl'}, "
              "--resume continues", file=sys.stderr)
        return 130
    except Exception as exc:  # executor failures (Dask unreachable, ...) without a traceback
        from .executors import ExecutorError
        if isinstance(exc, ExecutorError):
            print(f"rov-cosim campaign: error: {exc}", file=sys.stderr)
            return 2
        raise
    if summary["runs"] and summary["failed"] == summary["runs"]:
        first = summary["failed_runs"][0]
        print(f"rov-cosim campaign: error: all {summary['runs']} runs failed (run {first['index']}: "
              f"{first['error']}); see {args.out / 'runs.jsonl'}", file=sys.stderr)
        return 1
    if getattr(args, "quiet", False):
        return 0
    print((args.out / "summary.md").read_text(encoding="utf-8"), end="")
    print(f"wrote {args.out}/ (runs.jsonl, runs.csv, summary.json, summary.md"
          + ("" if args.no_plots else ", " + ", ".join(CAMPAIGN_FIGURES))
          + f") in {summary['wall_time_s']:.1f} s")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cosim.campaign`` (the same as ``rov-cosim campaign``)."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    p = argparse.ArgumentParser(prog="rov-cosim campaign", description=HELP, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return command(p.parse_args(argv))

