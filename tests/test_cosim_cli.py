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
    # T1 is the redundant thruster held at 500 N; it takes a quarter of the compensation of the
    # disturbance's change over its slow baseline (controller_c/README.md, Isolation)
    assert s["thrust"]["T1"]["commanded_pre_fault_mean_N"] == pytest.approx(500.0, abs=5.0)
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
    assert "plant.x_meas -> controller.x" in info.stdout and "controller.T4 -> plant.T4" in info.stdout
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
    # validation (as `validate` does) refuses it with the FMU's reason, before anything runs
    p = cli("run", "--scenario", str(sc), "--out", str(tmp_path / "v"), "--no-plots")
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert "ROVPlant refuses it" in p.stderr and "|fault_value| <= T_max = 3000" in p.stderr
    assert not (tmp_path / "v").exists()
    # without the checks, the FMU refuses it at t = 0: partial results, its reason in the message
    p = cli("run", "--scenario", str(sc), "--out", str(tmp_path / "o"), "--no-plots", "--no-validate")
    assert p.returncode == 1
    assert "stopped in plant at t=0 s" in p.stderr and "partial results written" in p.stderr
    assert "|fault_value| <= T_max" in p.stderr.splitlines()[-1]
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
    # on the reference model's quintic towards x_ref = 1 m: 2 s of its 12.8 s, 10u^3 - 15u^4 + 6u^5
    u = 2.0 / 12.8
    assert cols["plant.x"][-1] == pytest.approx(10 * u**3 - 15 * u**4 + 6 * u**5, abs=2e-3)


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


def cli_in(cwd: Path, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT)})


@needs_fmus
@pytest.mark.parametrize("engine", ["fmpy", "libcosim", "ecos"])
def test_engine_takes_relative_paths_and_stops_at_the_stop_time(tmp_path: Path, engine: str) -> None:
    # the README's `rov-cosim engine libcosim build/rov_system.ssp -o libcosim.csv`, from a directory
    # the child process (which runs in its own temporary directory) does not share
    (tmp_path / "build").mkdir()
    assert cli("pack-ssp", "--fmus", str(BUILD), "-o", str(tmp_path / "build" / "rov_system.ssp")).returncode == 0
    p = cli_in(tmp_path, "engine", engine, "build/rov_system.ssp", "--stop", "1", "-o", f"{engine}.csv")
    assert p.returncode == 0, p.stderr
    cols = read_csv(tmp_path / f"{engine}.csv")
    # 100 steps of 10 ms to exactly 1 s: fmpy's own loop (t += h while t < stop) takes one too many
    assert len(cols["time"]) == 100 and cols["time"][-1] == pytest.approx(1.0, abs=1e-12)
    assert "no fault detected" in p.stdout and "isolated T0" not in p.stdout


@needs_fmus
def test_engine_says_which_extra_a_missing_engine_needs(tmp_path: Path) -> None:
    ssp = tmp_path / "s.ssp"
    assert cli("pack-ssp", "--fmus", str(BUILD), "-o", str(ssp)).returncode == 0
    # the engine package hidden from the child's imports, as in an install without the [engines] extra
    shadow = tmp_path / "shadow"
    shadow.mkdir()
    (shadow / "sitecustomize.py").write_text(
        "import sys\nclass _Hide:\n    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] == 'libcosimpy':\n            raise ModuleNotFoundError(name)\n"
        "sys.meta_path.insert(0, _Hide())\n")
    p = subprocess.run([sys.executable, "-m", "cosim", "engine", "libcosim", str(ssp), "--stop", "0.1"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=60,
                       env={**os.environ, "PYTHONPATH": f"{shadow}{os.pathsep}{ROOT}"})
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert "libcosimpy" in p.stderr and '".[engines]"' in p.stderr and p.stderr.count("\n") == 1


IMPOSSIBLE = [
    ("[plant]\np1 = -3\n", "ROVPlant refuses it: invalid parameters: p1 = -3 must be > 0"),
    ('[fault]\nthruster = 2\ntype = "stuck"\ntime = 70.0\nvalue = 2000000.0\n', "|fault_value| <= T_max = 3000"),
    ("[controller]\nT_redundant = 5000\n", "ROVController refuses it: invalid parameters: |T_redundant| = 5000"),
    ("[experiment]\nstep = 0.05\n", "exceeds h_comm_max = 0.025 s"),
    ("[plant]\nfault_thruster = 7\n", "[plant] fault_thruster = 7 is outside the range [0, 4] ROVPlant declares"),
    ('[experiment]\nstop = 50.0\n[fault]\nthruster = 2\ntype = "stuck"\ntime = 70.0\nvalue = 2000.0\n',
     "[fault] time (70 s) is not before the stop time (50 s)"),
]


@needs_fmus
@pytest.mark.parametrize("text, reason", IMPOSSIBLE, ids=["p1", "fault_value", "T_redundant", "h_comm_max",
                                                          "declared_max", "fault_after_stop"])
def test_validate_and_run_refuse_what_the_fmus_refuse_with_their_reason(tmp_path: Path, text: str,
                                                                        reason: str) -> None:
    sc = tmp_path / "bad.toml"
    sc.write_text(text)
    v = cli("validate", "--scenario", str(sc), "--fmus", str(BUILD))
    r = cli("run", "--scenario", str(sc), "--fmus", str(BUILD), "--out", str(tmp_path / "o"), "--no-plots")
    for p in (v, r):
        assert p.returncode == 2, p.stdout + p.stderr
        assert p.stderr.count("\n") == 1 and reason in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert v.stderr == r.stderr            # the same check, the same message
    assert not (tmp_path / "o").exists()   # refused before anything ran


@needs_fmus
def test_quiet_is_errors_only_and_no_plots_removes_old_figures(tmp_path: Path) -> None:
    out = tmp_path / "o"
    first = cli("run", "--stop", "2", "--out", str(out), "--fmus", str(BUILD))
    assert first.returncode == 0 and (out / "fig2_outputs.png").is_file()
    again = cli("run", "--stop", "2", "--out", str(out), "--fmus", str(BUILD), "--no-plots", "-q")
    assert again.returncode == 0 and again.stdout == "" and again.stderr == ""
    assert not list(out.glob("*.png")) and "![" not in (out / "report.md").read_text()
    assert len(read_csv(out / "results.csv")["time"]) == 201


def _campaign(tmp_path: Path, extra: str = "") -> Path:
    text = (ROOT / "cosim" / "data" / "campaign.toml").read_text()
    for old, new in (("runs = 200", "runs = 3"), ("horizon = 150.0", "horizon = 1.0"), ("settle = 40.0", "settle = 0.1"),
                     ('# plant = "build/ROVPlant.fmu"', f'plant = "{BUILD / "ROVPlant.fmu"}"'),
                     ('# controller = "build/ROVController.fmu"', f'controller = "{BUILD / "ROVController.fmu"}"')):
        assert old in text
        text = text.replace(old, new)
    for old, new in (l.split("=>") for l in extra.splitlines() if l):
        assert old in text, old
        text = text.replace(old, new)
    f = tmp_path / "c.toml"
    f.write_text(text)
    return f


@needs_fmus
def test_a_campaign_where_every_run_fails_exits_1_and_keeps_the_fmus_reason(tmp_path: Path) -> None:
    # 50 ms is longer than the controller accepts (h_comm_max 25 ms): every run fails in its first doStep
    f = _campaign(tmp_path, "step = 0.01 =>step = 0.05 \ntime = [40.0, 100.0]=>time = [0.2, 0.8]")
    out = tmp_path / "out"
    p = cli("campaign", str(f), "--out", str(out), "--workers", "1", "--no-progress", "--no-plots")
    assert p.returncode == 1, p.stdout + p.stderr
    assert "rov-cosim campaign: error: all 3 runs failed" in p.stderr and "Traceback" not in p.stderr
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert len(rows) == 3 and all(r["status"] == "error" for r in rows)
    assert all("exceeds h_comm_max = 0.025 s" in r["error"] for r in rows), rows[0]["error"]


@needs_fmus
def test_campaign_quiet_prints_nothing_and_no_plots_removes_old_ones(tmp_path: Path) -> None:
    f = _campaign(tmp_path, "time = [40.0, 100.0]=>time = [0.2, 0.8]")
    out = tmp_path / "out"
    (out).mkdir()
    for name in ("confusion.png", "delays.png", "deviation.png"):
        (out / name).write_bytes(b"an old figure")
    p = cli("campaign", str(f), "--out", str(out), "--workers", "1", "--no-plots", "-q")
    assert p.returncode == 0 and p.stdout == "" and p.stderr == "", p.stdout + p.stderr
    assert not list(out.glob("*.png")) and (out / "summary.json").is_file()


@needs_fmus
def test_report_prints_the_tiny_yaw_errors_it_has(paper: Path) -> None:
    # 6.4e-8 deg used to be printed as "0.000 deg"
    s = json.loads((paper / "summary.json").read_text())
    report = (paper / "report.md").read_text()
    assert f"{s['errors_pre_fault']['phi_deg']:.2e} deg" in report and "0.000 deg" not in report


@needs_fmus
def test_a_stop_option_off_the_step_grid_is_the_options_error() -> None:
    p = cli("run", "--stop", "10.005", "--out", "never-written", "--no-plots")
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert p.stderr.startswith("rov-cosim: error: --stop 10.005: stop - start = 10.005 s is not a whole number "
                               "of steps of 0.01 s"), p.stderr
    assert not (ROOT / "never-written").exists()


def test_scheduler_without_dask_names_the_install_command(monkeypatch: pytest.MonkeyPatch) -> None:
    from cosim.campaign.executors import DaskExecutor, ExecutorError
    monkeypatch.setitem(sys.modules, "distributed", None)   # import distributed -> ImportError
    with pytest.raises(ExecutorError) as err:
        DaskExecutor("tcp://127.0.0.1:1")
    assert 'pip install ".[dask]"' in str(err.value) and "rov-ftc-fmu[dask]" not in str(err.value)
