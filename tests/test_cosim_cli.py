"""The rov-cosim command line end to end: the paper run and its files, SSP packing and running,
info/validate, help, and the failure paths (bad FMU, Ctrl-C) with partial results and exit codes."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.results import read_csv

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build"
HAVE_FMUS = (BUILD / "ROVPlant.fmu").is_file() and (BUILD / "ROVController.fmu").is_file()
needs_fmus = pytest.mark.skipif(not HAVE_FMUS, reason="FMUs not built (fmus/build.py)")


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    p = cli("run", "--out", str(out), "--fmus", str(BUILD))
    assert p.returncode == 0, p.stderr
    assert "detected at 70.0" in p.stdout and "isolated T2" in p.stdout
    return out


def test_help_in_the_spirit_of_fmpy() -> None:
    p = cli("--help")
    assert p.returncode == 0
    # like `fmpy --help`: runnable examples first, then the commands; and what the exit codes mean
    assert "    rov-cosim run --out results/paper\n" in p.stdout and "Exit codes: 0 done" in p.stdout
    for sub in ("run", "validate", "pack-ssp", "info", "engine"):
        assert sub in p.stdout
        q = cli(sub, "--help")
        assert q.returncode == 0 and "usage: rov-cosim " + sub in q.stdout


@needs_fmus
def test_paper_run_writes_every_result(paper: Path) -> None:
    for f in ("results.csv", "summary.json", "report.md", "fig2_outputs.png", "fig3_thrusters.png",
              "fig4_observation_errors.png", "fig5_sliding_surfaces.png"):
        assert (paper / f).stat().st_size > 0, f
    report = (paper / "report.md").read_text()
    for fig in ("fig2_outputs.png", "fig3_thrusters.png", "fig4_observation_errors.png", "fig5_sliding_surfaces.png"):
        assert f"]({fig})" in report


@needs_fmus
def test_paper_run_summary_meets_the_paper_figures(paper: Path) -> None:
    s = json.loads((paper / "summary.json").read_text())
    assert s["completed"] and s["steps"] == 15000 and s["step_s"] == 0.01 and s["exchange"] == "gauss-seidel"
    assert s["order"] == ["controller", "plant"]
    assert 0.0 <= s["detection"]["delay_s"] <= 0.2 and not s["detection"]["false_alarm"]
    assert s["isolation"]["thruster"] == 2 and s["isolation"]["time_s"] >= s["detection"]["time_s"]
    pre, rec = s["errors_pre_fault"], s["errors_recovered"]
    assert pre["window_s"] == [40.0, 70.0] and rec["window_s"] == [100.0, 150.0]
    for e in (pre, rec):
        assert e["x_m"] <= 0.01 and e["y_m"] <= 0.01 and e["phi_deg"] <= 0.5
    assert s["recovery_time_s"] is not None and s["recovery_time_s"] <= 100.0
    assert 2000.0 <= s["peak_thrust_N"] <= 3000.0
    assert s["thrust"]["T1"]["commanded_pre_fault_mean_N"] == pytest.approx(500.0, abs=1e-6)
    assert s["wall_time_s"] > 0 and s["us_per_step"] > 0
    assert all(v is True for v in s["checks"].values()), s["checks"]


@needs_fmus
def test_csv_has_time_connected_and_key_variables(paper: Path) -> None:
    cols = read_csv(paper / "results.csv")
    for name in ["time"] + [f"plant.{v}" for v in ("x", "y", "phi", "x_dot", "y_dot", "phi_dot", "T2_actual")] + \
            [f"controller.{v}" for v in ("T1", "T2", "T3", "T4", "xi1", "s1", "fault_detected", "fault_thruster",
                                         "t_detect", "t_isolate", "fault_estimate")]:
        assert name in cols, name
    t = cols["time"]
    assert len(t) == 15001 and t[0] == 0.0 and t[-1] == pytest.approx(150.0)
    # the fault: T2 delivers 2000 N from 70 s on, the controller stops commanding it after isolation
    k = np.searchsorted(t, 71.0)
    assert cols["plant.T2_actual"][k] == 2000.0 and cols["controller.fault_thruster"][-1] == 2


@needs_fmus
def test_pack_ssp_then_run_from_it_gives_the_same_run(tmp_path: Path, paper: Path) -> None:
    ssp = tmp_path / "rov_system.ssp"
    p = cli("pack-ssp", "--plant", str(BUILD / "ROVPlant.fmu"), "--controller", str(BUILD / "ROVController.fmu"),
            "-o", str(ssp))
    assert p.returncode == 0, p.stderr
    info = cli("info", str(ssp))
    assert info.returncode == 0
    assert "plant.x -> controller.x" in info.stdout and "controller.T4 -> plant.T4" in info.stdout
    assert "p1 = 3300.0" in info.stdout and "fault_thruster = 2" in info.stdout
    out = tmp_path / "from_ssp"
    q = cli("run", "--ssp", str(ssp), "--out", str(out), "--no-plots")
    assert q.returncode == 0, q.stderr
    a, b = read_csv(paper / "results.csv"), read_csv(out / "results.csv")
    for name in ("plant.x", "plant.phi", "controller.T3", "controller.s2"):
        assert np.array_equal(a[name], b[name]), name


@needs_fmus
def test_info_and_validate_fmus() -> None:
    p = cli("info", str(BUILD / "ROVController.fmu"))
    assert p.returncode == 0
    assert "fault_detected" in p.stdout and "step 0.01" in p.stdout
    v = cli("validate", "--fmus", str(BUILD))
    assert v.returncode == 0, v.stderr
    assert "ROVPlant.fmu: ok" in v.stdout and "ROVController.fmu: ok" in v.stdout


@needs_fmus
def test_debug_logging_shows_the_fmus_own_messages(tmp_path: Path) -> None:
    quiet = cli("run", "-vv", "--stop", "0.05", "--out", str(tmp_path / "a"), "--no-plots", "--no-validate")
    loud = cli("run", "-vv", "--debug-logging", "--stop", "0.05", "--out", str(tmp_path / "b"), "--no-plots",
               "--no-validate")
    assert quiet.returncode == 0 and loud.returncode == 0, loud.stderr
    assert "cosim.fmu.plant: [logAll] fmi2DoStep" not in quiet.stderr
    assert "cosim.fmu.plant: [logAll] fmi2DoStep" in loud.stderr
    assert "cosim.fmu.controller: [logAll] fmi2DoStep" in loud.stderr


@needs_fmus
def test_exchange_and_horizon_from_the_command_line(tmp_path: Path) -> None:
    p = cli("run", "--exchange", "jacobi", "--stop", "80", "--out", str(tmp_path), "--no-plots")
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["exchange"] == "jacobi" and s["t_end_s"] == pytest.approx(80.0) and s["isolation"]["thruster"] == 2


def test_bad_fmu_is_one_line_and_exit_1(tmp_path: Path) -> None:
    broken = tmp_path / "ROVPlant.fmu"
    broken.write_bytes(b"PK\x03\x04 definitely not an FMU")
    p = cli("run", "--plant", str(broken), "--controller", str(BUILD / "ROVController.fmu"), "--out", str(tmp_path / "o"))
    assert p.returncode == 1
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "ROVPlant.fmu" in lines[0] and "Traceback" not in p.stderr


@needs_fmus
def test_fmu_refusal_keeps_results_and_names_the_fmu(tmp_path: Path) -> None:
    sc = tmp_path / "impossible.toml"
    sc.write_text('[fault]\nthruster = 1\ntype = "stuck"\ntime = 0.5\nvalue = 1e9\n')  # |T-bar| > T_max
    p = cli("run", "--scenario", str(sc), "--out", str(tmp_path / "o"), "--no-plots")
    assert p.returncode == 1
    assert "stopped in plant at t=0 s" in p.stderr and "partial results written" in p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert not s["completed"] and s["stopped_in"] == "plant"
    assert (tmp_path / "o" / "results.csv").is_file()


@needs_fmus
def test_engine_subcommand_runs_the_ssp_elsewhere(tmp_path: Path) -> None:
    ssp = tmp_path / "rov_system.ssp"
    assert cli("pack-ssp", "--fmus", str(BUILD), "-o", str(ssp)).returncode == 0
    out = tmp_path / "new dir" / "lc.csv"          # its directory is created
    p = cli("engine", "libcosim", str(ssp), "--stop", "2", "-o", str(out))
    assert p.returncode == 0, p.stderr
    cols = read_csv(out)
    assert len(cols["time"]) == 200 and cols["time"][-1] == pytest.approx(2.0)
    assert cols["plant.x"][-1] > 0.05   # moving towards the set point


@needs_fmus
def test_an_output_that_cannot_be_written_is_one_line_and_exit_1(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("a file where the output directory should go")
    p = cli("run", "--stop", "0.05", "--out", str(blocker / "o"), "--no-plots", "--no-validate")
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rov-cosim: error:") and str(blocker) in lines[0]


@needs_fmus
@pytest.mark.parametrize("engine", ["fmpy", "libcosim", "ecos"])
@pytest.mark.parametrize("args, words", [(["--stop", "1e308"], ["more than 1.8e+308 steps", "SSP step annotation"]),
                                         (["--stop", "1", "--step", "1e-300"], ["1e+300 steps of 1e-300 s"])])
def test_engine_horizon_beyond_the_step_limit_is_a_usage_error(tmp_path: Path, engine: str, args: list[str],
                                                               words: list[str]) -> None:
    """The engine drivers took round(stop / step) (OverflowError in the child for --stop 1e308)
    and fmpy's simulate_ssp would have stepped for ever: refused like a scenario's horizon,
    before any engine starts."""
    ssp = tmp_path / "rov_system.ssp"
    assert cli("pack-ssp", "--fmus", str(BUILD), "-o", str(ssp)).returncode == 0
    out = tmp_path / "e.csv"
    p = cli("engine", engine, str(ssp), *args, "-o", str(out), timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rov-cosim: error: --stop") and "limit is 1000000" in lines[0]
    for w in words:
        assert w in lines[0], lines[0]
    assert not out.exists()
