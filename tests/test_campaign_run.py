"""Campaigns end to end on the real FMUs: CLI, result rows, summary, resume after Ctrl-C, Dask.

A short campaign (40 s horizon) keeps this quick; the shipped 200-run campaign is a command
(docs/campaign.md), not a test.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fmi_support import private_fmu_copies
from proc_support import ctrl_c, popen_interruptible

from cosim.campaign import SHIPPED_CAMPAIGN, draw_run, load_campaign
from cosim.campaign.runner import CampaignAbort, run_campaign

ROOT = Path(__file__).resolve().parents[1]


def campaign_text(fmus: tuple[Path, Path], runs: int) -> str:
    text = SHIPPED_CAMPAIGN.read_text()
    for old, new in (("runs = 200", f"runs = {runs}"), ("horizon = 150.0", "horizon = 40.0"),
                     ("time = [40.0, 100.0]", "time = [15.0, 30.0]"), ("settle = 40.0", "settle = 15.0"),
                     ("fault_free_every = 5", "fault_free_every = 3"),
                     ('# plant = "build/ROVPlant.fmu"', f'plant = "{fmus[0]}"'),
                     ('# controller = "build/ROVController.fmu"', f'controller = "{fmus[1]}"')):
        assert old in text, old
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return private_fmu_copies(tmp_path_factory.mktemp("fmus"))


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", "campaign", *args, "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


def rows_of(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def local_campaign(fmus, tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    f = d / "small.toml"
    f.write_text(campaign_text(fmus, 6))
    proc = cli(str(f), "--out", str(d / "out"), "--workers", "2")
    return f, d / "out", proc


def test_cli_campaign_writes_one_row_per_run_and_the_summary(local_campaign) -> None:
    f, out, proc = local_campaign
    assert proc.returncode == 0, proc.stderr
    assert "| detection rate |" in proc.stdout
    rows = rows_of(out)
    assert sorted(r["index"] for r in rows) == list(range(6))
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["fault_free_runs"] == 2 and summary["faulty_runs"] == 4
    assert sum(map(sum, summary["confusion_matrix"]["rows_true_cols_isolated"])) == 6
    for name in ("summary.md", "runs.csv", "confusion.png", "delays.png", "deviation.png", "campaign.json"):
        assert (out / name).stat().st_size > 0, name
    assert len((out / "runs.csv").read_text().splitlines()) == 7


def test_rows_carry_the_runs_draw_and_consistent_fdi_times(local_campaign) -> None:
    f, out, _ = local_campaign
    spec = load_campaign(f)
    for r in rows_of(out):
        d = draw_run(spec, r["index"])
        assert (r["fault_kind"], r["fault_thruster"]) == (d.fault_kind, d.fault_thruster)
        assert r["p3"] == d.plant_parameters["p3"] and r["Vcx"] == d.Vcx
        if d.fault_thruster:
            assert r["fault_time"] == d.fault_time and r["fault_value"] == d.fault_value
        if r["detected"]:
            assert r["t_detect"] >= r["fault_time"]
            assert r["detection_delay"] == pytest.approx(r["t_detect"] - r["fault_time"], abs=1e-12)
        if r["isolation_delay"] is not None:
            assert r["isolation_delay"] >= r["detection_delay"]
        if not d.fault_thruster:
            assert r["false_alarm"] == (r["t_detect"] is not None)
        # the position error is measured and small for a fault-tolerant loop
        assert 0.0 <= r["max_pos_dev"] < 0.5


def test_a_second_campaign_into_the_same_directory_needs_resume(local_campaign) -> None:
    f, out, _ = local_campaign
    proc = cli(str(f), "--out", str(out))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "already holds 6 runs; use --resume" in proc.stderr


def test_resume_after_ctrl_c_loses_nothing_and_reruns_nothing(fmus, tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text(campaign_text(fmus, 24))
    out = tmp_path / "out"
    proc = popen_interruptible([sys.executable, "-m", "cosim", "campaign", str(f), "--out", str(out),
                                "--workers", "1", "--no-progress", "--no-plots"])
    log = out / "runs.jsonl"
    deadline = time.monotonic() + 120
    while not (log.exists() and log.read_text().count("\n") >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    ctrl_c(proc)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    first = log.read_text()
    n_first = first.count("\n")
    assert 2 <= n_first < 24, "the campaign should have been stopped part-way"
    assert all(json.loads(line)["status"] == "ok" for line in first.splitlines())
    # a half-written line, as left by a power cut, is dropped on resume
    with open(log, "a") as fh:
        fh.write('{"index": 23, "status": "o')
    proc2 = cli(str(f), "--out", str(out), "--resume", "--no-plots")
    assert proc2.returncode == 0, proc2.stderr
    text = log.read_text()
    assert text.startswith(first)                          # finished runs kept as they were
    assert sorted(r["index"] for r in rows_of(out)) == list(range(24))   # each run exactly once


def test_resume_refuses_another_campaign(local_campaign, fmus, tmp_path: Path) -> None:
    f, out, _ = local_campaign
    other = tmp_path / "other.toml"
    other.write_text(campaign_text(fmus, 6).replace("seed = 20261212", "seed = 7"))
    with pytest.raises(CampaignAbort, match="holds runs of a different campaign"):
        run_campaign(load_campaign(other), out, resume=True, progress=False)


def test_dask_cluster_gives_the_same_rows_as_the_local_pool(local_campaign, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    f, out, _ = local_campaign
    from dataclasses import replace
    spec = replace(load_campaign(f), runs=3)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        run_campaign(spec, tmp_path / "dask", scheduler=client, progress=False, plots=False)
    local = {r["index"]: r for r in rows_of(out)}
    dask_rows = rows_of(tmp_path / "dask")
    assert sorted(r["index"] for r in dask_rows) == [0, 1, 2]
    for r in dask_rows:
        expect = dict(local[r["index"]], wall_time=None, cpu_time=None)
        assert dict(r, wall_time=None, cpu_time=None) == expect
