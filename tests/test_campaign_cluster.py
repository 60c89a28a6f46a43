"""Campaigns on a real Dask cluster: a scheduler and two workers as separate processes on 127.0.0.1.

One worker is killed (SIGKILL, as a crashed machine) while it holds runs: the scheduler hands its
runs to the other worker and the campaign still reports every run exactly once, with the very
statistics of a local run of the same seed.  Ctrl-C of the campaign and ``--resume`` on the
cluster keep the finished rows and repeat none, with the FMUs shipped to the workers.  24 runs of the shipped campaign (``--runs``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from fmi_support import private_fmu_copies
from proc_support import ctrl_c, popen_interruptible

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
RUNS = 24
# rows written before the kill / the Ctrl-C: some done, most still to do
ROWS_BEFORE = 4


@dataclass
class Cluster:
    address: str
    workers: dict[str, subprocess.Popen]     # by worker name
    logs: Path


def _env() -> dict[str, str]:
    # the workers import cosim to run the tasks: the checkout's package, wherever they start
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    """``dask scheduler`` on a port the OS picks (its address from the scheduler file) and two
    ``dask worker`` processes of one thread each, without nanny: a killed worker stays dead."""
    logs = tmp_path / "dask"
    logs.mkdir()
    sched_file = logs / "scheduler.json"
    procs: list[subprocess.Popen] = []

    def start(name: str, *args: str) -> subprocess.Popen:
        env = _env()
        # a temp folder of its own per process: where shipped FMUs land (as on separate machines)
        env["TMPDIR"] = str(logs / f"{name}-tmp")
        Path(env["TMPDIR"]).mkdir()
        with open(logs / f"{name}.log", "w") as log:
            p = subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=logs, env=env,
                                 stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
        procs.append(p)
        return p

    try:
        sched = start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                      "--scheduler-file", str(sched_file))
        deadline = time.monotonic() + 60
        while not (sched_file.exists() and sched_file.stat().st_size):
            assert sched.poll() is None and time.monotonic() < deadline, (logs / "scheduler.log").read_text()
            time.sleep(0.05)
        time.sleep(0.1)  # the file is written in one go, but give the writer its close
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = {name: start(name, "worker", address, "--name", name, "--nthreads", "1", "--no-nanny",
                               "--no-dashboard", "--host", "127.0.0.1")
                   for name in ("w1", "w2")}
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield Cluster(address, workers, logs)
    finally:
        for p in reversed(procs):
            _stop(p)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return private_fmu_copies(tmp_path_factory.mktemp("fmus"))


def campaign_cmd(fmus: tuple[Path, Path], out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "cosim", "campaign", "shipped", "--runs", str(RUNS), "--out", str(out),
            "--plant", str(fmus[0]), "--controller", str(fmus[1]), "--no-plots", "--no-progress", *extra]


def rows_of(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


_TIMING = ("wall_time", "cpu_time", "run_wall_time_s", "wall_time_s")


def without_timing(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: without_timing(v) for k, v in d.items() if k not in _TIMING}
    if isinstance(d, list):
        return [without_timing(v) for v in d]
    return d


@pytest.fixture(scope="module")
def local(fmus, tmp_path_factory) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The same campaign (seed, runs, FMUs) on a local process pool: rows by index and summary."""
    out = tmp_path_factory.mktemp("local") / "out"
    proc = subprocess.run(campaign_cmd(fmus, out, "--workers", "2", "-q"), cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = sorted(rows_of(out), key=lambda r: r["index"])
    assert [r["index"] for r in rows] == list(range(RUNS))
    return rows, json.loads((out / "summary.json").read_text())


def wait_for_rows(proc: subprocess.Popen, log: Path, n: int, timeout: float = 120.0) -> int:
    deadline = time.monotonic() + timeout
    while True:
        k = log.read_bytes().count(b"\n") if log.exists() else 0
        if k >= n:
            return k
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{k} rows after {timeout} s"
        time.sleep(0.005)


def assert_same_campaign(out: Path, local: tuple[list[dict[str, Any]], dict[str, Any]]) -> None:
    rows = rows_of(out)
    indices = [r["index"] for r in rows]
    assert len(indices) == RUNS and sorted(indices) == list(range(RUNS)), indices   # each run exactly once
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    local_rows, local_summary = local
    by_index = sorted(rows, key=lambda r: r["index"])
    # same FMUs, same draws, same stepping loop: the rows are bit-identical, whichever worker ran them
    assert [without_timing(r) for r in by_index] == [without_timing(r) for r in local_rows]
    summary = json.loads((out / "summary.json").read_text())
    assert without_timing(summary) == without_timing(local_summary)
    assert summary["runs"] == RUNS and summary["detection_rate"] == local_summary["detection_rate"]


def test_a_campaign_survives_a_worker_killed_mid_campaign(cluster: Cluster, fmus, local, tmp_path: Path) -> None:
    out = tmp_path / "cluster"
    t0 = time.monotonic()
    proc = subprocess.Popen(campaign_cmd(fmus, out, "--scheduler", cluster.address), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        rows_at_kill = wait_for_rows(proc, out / "runs.jsonl", ROWS_BEFORE)
        with distributed.Client(cluster.address, timeout=30) as client:
            names = {addr: w["name"] for addr, w in client.scheduler_info()["workers"].items()}
            held = {names[addr]: len(keys) for addr, keys in client.processing().items() if addr in names}
        victim = max(held, key=lambda n: held[n])
        assert held[victim] >= 1, held           # the killed worker holds runs that must be redone
        cluster.workers[victim].send_signal(signal.SIGKILL)
        cluster.workers[victim].wait(timeout=10)
        t_kill = time.monotonic() - t0
        assert rows_at_kill < RUNS, "the campaign ended before the kill"
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert cluster.workers["w1" if victim == "w2" else "w2"].poll() is None   # the other one did the rest
    assert_same_campaign(out, local)
    print(f"cluster: {RUNS} runs, worker {victim} killed at {t_kill:.2f} s after {rows_at_kill} rows "
          f"holding {held[victim]} runs; {len(rows_of(out))} rows, statistics equal to the local run")


def test_resume_after_ctrl_c_on_the_cluster_keeps_the_rows_and_repeats_none(cluster: Cluster, fmus, local,
                                                                            tmp_path: Path) -> None:
    # with the FMUs shipped to the workers through the scheduler (no shared file system needed)
    out = tmp_path / "cluster"
    log = out / "runs.jsonl"
    proc = popen_interruptible(campaign_cmd(fmus, out, "--scheduler", cluster.address, "--ship-fmus"))
    try:
        wait_for_rows(proc, log, ROWS_BEFORE)
        ctrl_c(proc)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    first = log.read_text()
    n_first = first.count("\n")
    assert ROWS_BEFORE <= n_first < RUNS, "the campaign should have been stopped part-way"
    assert len({json.loads(line)["index"] for line in first.splitlines()}) == n_first
    resumed = subprocess.run(campaign_cmd(fmus, out, "--scheduler", cluster.address, "--ship-fmus", "--resume", "-q"),
                             cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert resumed.returncode == 0, resumed.stderr
    assert log.read_text().startswith(first)               # the finished rows kept as they were
    assert_same_campaign(out, local)                       # each run exactly once, the local statistics
    for name in cluster.workers:   # each worker ran from its own copy, named by the content's hash
        shipped = {p.name: p.read_bytes() for p in (cluster.logs / f"{name}-tmp" / "rov-cosim-fmus").glob("*/*.fmu")}
        assert shipped == {f.name: f.read_bytes() for f in fmus}, name
    print(f"cluster resume: {n_first} rows before Ctrl-C, {RUNS - n_first} after --resume")


def test_ship_fmus_without_a_cluster_is_a_usage_error(fmus, tmp_path: Path) -> None:
    proc = subprocess.run(campaign_cmd(fmus, tmp_path / "out", "--ship-fmus"), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--ship-fmus" in proc.stderr and "needs --scheduler" in proc.stderr, proc.stderr
    assert not (tmp_path / "out" / "runs.jsonl").exists()
