"""The campaign runner: run the runs of a campaign not yet recorded, append one row per run, summarise, plot.

Output directory (``--out``, default ``results/campaign``):

* ``campaign.json`` - the validated campaign, its fingerprint and the FMUs' GUIDs (checked on
  ``--resume``);
* ``fmus/`` - copies of the two FMUs taken when the campaign starts: every run, also after
  ``--resume``, uses these (``build/`` may be rebuilt meanwhile);
* ``runs.jsonl`` - one JSON object per finished run, appended and flushed as each run finishes,
  in completion order: an interrupted campaign loses no finished run, and ``--resume`` skips the
  run indices already there (a half-written last line is dropped);
* ``runs.csv`` (sorted by run index), ``summary.json``, ``summary.md``, ``confusion.png``,
  ``delays.png``, ``deviation.png`` - written when the campaign ends (also after Ctrl-C, for
  what is done).
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from .spec import CampaignError, CampaignSpec
from .case import ROW_FIELDS, RunTask, run_one

__all__ = ["CAMPAIGN_FIGURES", "CampaignAbort", "ResultLog", "run_campaign", "write_summary"]

log = logging.getLogger(__name__)


class CampaignAbort(CampaignError):
    """The campaign cannot start (bad output directory, mismatched resume, missing FMU)."""


class ResultLog:
    """The append-only run log ``runs.jsonl``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def load(self, repair: bool = False) -> dict[int, dict[str, Any]]:
        """Rows by run index.  A last line without its newline (the process died while writing
        it) is ignored and, with ``repair``, cut off so that appending starts on a fresh line."""
        rows: dict[int, dict[str, Any]] = {}
        if not self.path.exists():
            return rows
        data = self.path.read_bytes()
        good_end = 0
        pos = 0
        while pos < len(data):
            nl = data.find(b"\n", pos)
            if nl < 0:
                break
            line = data[pos:nl].strip()
            if line:
                try:
                    row = json.loads(line)
                    rows[int(row["index"])] = row
                except (ValueError, KeyError, TypeError) as exc:
                    lineno = data.count(b"\n", 0, pos) + 1
                    raise CampaignAbort(f"{self.path}: line {lineno} is not a result row ({exc}); "
                                        "move the file away to start over") from None
            pos = good_end = nl + 1
        if repair and good_end < len(data):
            log.warning("%s: dropping a half-written last line", self.path)
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
        return rows

    def __enter__(self) -> "ResultLog":
        self._fh = open(self.path, "a", encoding="utf-8")
        return self

    def append(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(row, allow_nan=False, default=_json_default) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def __exit__(self, *exc: object) -> None:
        self._fh.close()


def _json_default(o: Any) -> Any:
    if hasattr(o, "item"):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _header(spec: CampaignSpec, plant: Path, controller: Path) -> dict[str, Any]:
    from ..fmu import load_model_description
    guids = {}
    for name, path in (("plant", plant), ("controller", controller)):
        try:
            md = load_model_description(path, validate=True)
        except Exception as exc:
            raise CampaignAbort(f"{path}: {exc}") from None
        guids[name] = md.guid
    return {"campaign": spec.to_json(), "fingerprint": spec.fingerprint(),
            "plant": str(plant), "controller": str(controller), "guids": guids}


def _check_resume(out: Path, header: dict[str, Any]) -> None:
    path = out / "campaign.json"
    if not path.exists():
        return
    old = json.loads(path.read_text(encoding="utf-8"))
    if old.get("fingerprint") != header["fingerprint"]:
        raise CampaignAbort(f"{out}: holds runs of a different campaign (fingerprint "
                            f"{old.get('fingerprint')} != {header['fingerprint']}); resume with the "
                            "same campaign file or choose another --out")
    if old.get("guids") != header["guids"]:
        log.warning("the FMUs' GUIDs changed since the first part of this campaign: %s -> %s",
                    old.get("guids"), header["guids"])


def write_summary(out: Path, rows: Sequence[dict[str, Any]], spec: CampaignSpec,
                  plots: bool = True) -> dict[str, Any]:
    """Writes runs.csv, summary.json, summary.md and the plots; returns the summary."""
    from .stats import summarize, summary_markdown
    rows = sorted(rows, key=lambda r: r["index"])
    with open(out / "runs.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=ROW_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in ROW_FIELDS})
    summary = summarize(rows, spec.to_json())
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    md = summary_markdown(summary, f"Campaign `{spec.name}`: {summary['runs']} runs, seed {spec.seed}")
    (out / "summary.md").write_text(md, encoding="utf-8")
    for name in CAMPAIGN_FIGURES:  # every PNG in ``out`` belongs to these rows, also with --no-plots
        (out / name).unlink(missing_ok=True)
    if plots and rows:
        from .plots import plot_campaign
        plot_campaign(rows, summary, out)
    return summary


#: The PNGs :func:`write_summary` draws (cosim.campaign.plots).
CAMPAIGN_FIGURES = ("confusion.png", "delays.png", "deviation.png")


def _tasks(spec: CampaignSpec, indices: Sequence[int], plant: Path | str, controller: Path | str,
           backend: str) -> Iterator[RunTask]:
    for i in indices:
        yield RunTask(spec, i, str(plant), str(controller), backend)


def run_campaign(spec: CampaignSpec, out: Path, workers: int | None = None,
                 scheduler: Any = None, resume: bool = False, backend: str = "auto",
                 progress: bool = True, plots: bool = True,
                 plant: Path | None = None, controller: Path | None = None,
                 fmu_dir: Path | None = None, ship_fmus: bool = False) -> dict[str, Any]:
    """Runs the runs of ``spec`` not yet in ``out/runs.jsonl`` and writes the summary.

    Raises :class:`CampaignAbort` before anything runs if the output directory holds another
    campaign (or any runs without ``resume``) or an FMU is missing or invalid.  Ctrl-C stops
    the campaign after the finished runs are written, writes the summary of what is done and
    re-raises ``KeyboardInterrupt``.

    ``ship_fmus`` (with ``scheduler``): the workers get the FMUs from the scheduler instead of
    reading ``out/fmus`` (workers without the campaign's file system).
    """
    from .executors import make_executor
    from ..errors import FMUError
    from ..locate import find_fmus
    if ship_fmus and scheduler is None:
        raise CampaignAbort("--ship-fmus sends the FMUs to the workers of a Dask cluster: it needs --scheduler")
    try:  # the lookup of every subcommand (cosim.locate): named files, build/, the installed copies
        plant, controller = find_fmus(fmu_dir, plant or spec.plant, controller or spec.controller)
    except FMUError as exc:
        raise CampaignAbort(str(exc)) from None
    out.mkdir(parents=True, exist_ok=True)
    results = ResultLog(out / "runs.jsonl")
    snapshot = out / "fmus"
    snap_plant, snap_ctrl = snapshot / "ROVPlant.fmu", snapshot / "ROVController.fmu"
    if resume and snap_plant.is_file() and snap_ctrl.is_file():
        # Continue with the FMUs the campaign started with: one campaign, one pair of binaries.
        header = _header(spec, snap_plant, snap_ctrl)
        _check_resume(out, header)
        for given, snap in ((plant, snap_plant), (controller, snap_ctrl)):
            if given.is_file() and given.read_bytes() != snap.read_bytes():
                log.warning("resuming with the FMU the campaign started with (%s), not %s", snap, given)
        done = results.load(repair=True)
    else:
        header = _header(spec, plant, controller)
        if resume:
            _check_resume(out, header)
            done = results.load(repair=True)
        else:
            done = results.load()
            if done:
                raise CampaignAbort(f"{out}: already holds {len(done)} runs; use --resume to continue "
                                    "that campaign or choose another --out")
            results.path.unlink(missing_ok=True)
        # Private copies: build/ may be rebuilt while the campaign runs.
        snapshot.mkdir(exist_ok=True)
        for src, dst in ((plant, snap_plant), (controller, snap_ctrl)):
            tmp = dst.with_suffix(".tmp")
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)
        header.update(plant_source=header["plant"], controller_source=header["controller"],
                      plant=str(snap_plant), controller=str(snap_ctrl))
    plant, controller = snap_plant, snap_ctrl
    (out / "campaign.json").write_text(json.dumps(header, indent=2) + "\n", encoding="utf-8")
    todo = [i for i in range(spec.runs) if i not in done]
    if done:
        log.info("resuming: %d of %d runs done, %d to go", len([i for i in done if i < spec.runs]),
                 spec.runs, len(todo))
    interrupted: KeyboardInterrupt | None = None
    wall0 = time.perf_counter()
    if todo:
        from tqdm import tqdm
        executor: Any = None
        bar: Any = None
        counts = {"detected": 0, "false_alarms": 0}

        def record(row: dict[str, Any]) -> None:
            results.append(row)
            done[int(row["index"])] = row
            counts["detected"] += bool(row.get("detected"))
            counts["false_alarms"] += bool(row.get("false_alarm"))
            bar.set_postfix(counts, refresh=False)
            bar.update(1)

        # everything from here on inside the try: a Ctrl-C at any point (the pool's workers are
        # still starting in the first second) ends with the summary of what is done
        try:
            with results:
                executor = make_executor(workers, scheduler)
                log.info("campaign %s: %d runs on %s", spec.name, len(todo), executor.describe())
                bar = tqdm(total=len(todo), unit="run", desc=spec.name,
                           disable=not (progress and sys.stderr.isatty()), dynamic_ncols=True)
                task_fmus = executor.ship([plant, controller]) if ship_fmus else [plant, controller]
                try:
                    for row in executor.map_unordered(run_one, _tasks(spec, todo, *task_fmus, backend)):
                        record(row)
                except KeyboardInterrupt as exc:
                    interrupted = exc
                    log.warning("interrupted: finishing the runs already running (Ctrl-C again to drop them)")
                    for row in executor.drain():
                        record(row)
        except KeyboardInterrupt as exc:  # the second Ctrl-C, or one before the first run was submitted
            interrupted = exc
        finally:
            if executor is not None:
                executor.close()
            if bar is not None:
                bar.close()
    rows = [r for i, r in done.items() if i < spec.runs]
    summary = write_summary(out, rows, spec, plots=plots)
    summary["wall_time_s"] = time.perf_counter() - wall0
    if interrupted is not None:
        log.warning("interrupted after %d of %d runs; `--resume` continues", len(rows), spec.runs)
        raise interrupted
    return summary
