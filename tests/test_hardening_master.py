"""The master (rov-cosim) under faults: a missing, corrupted or unloadable FMU, a modelDescription
that does not match the SSP, an FMU that returns fmi2Error mid-run.  Each gives one clear error
line, a non-zero exit code and no traceback; a run that stopped keeps what it recorded.

The failing FMUs are real builds of ours with one function broken (hardening/broken_fmu.py).
"""
from __future__ import annotations

import csv
import io
import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hardening"))
from broken_fmu import corrupt_binary, failing_fmu  # noqa: E402
from testsupport import ROOT, defined_models, fmu_dir  # noqa: E402

pytestmark = pytest.mark.skipif(not {"ROVPlant", "ROVController"} <= set(defined_models()),
                                reason="needs both FMUs defined in fmus/")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fmus")
    for m in ("ROVPlant", "ROVController"):
        (d / f"{m}.fmu").write_bytes((fmu_dir() / f"{m}.fmu").read_bytes())
    return d


def cosim(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)


def assert_clear_failure(p: subprocess.CompletedProcess[str], *must_mention: str) -> str:
    assert p.returncode != 0, p.stdout + p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    err = [ln for ln in p.stderr.splitlines() if "rov-cosim:" in ln]
    assert len(err) == 1, p.stderr
    for word in must_mention:
        assert word in err[0], (word, p.stderr)
    return err[0]


def run_args(fmus: Path, out: Path, plant: Path | None = None, controller: Path | None = None) -> list[str | Path]:
    return ["run", "--plant", plant or fmus / "ROVPlant.fmu", "--controller", controller or fmus / "ROVController.fmu",
            "--stop", "10", "--out", out, "--no-plots", "-q"]


@pytest.mark.parametrize("kind", ["missing", "not a zip", "truncated", "binary not loadable"])
def test_unusable_plant_fmu_is_one_clear_error(fmus: Path, tmp_path: Path, kind: str) -> None:
    bad = tmp_path / "ROVPlant.fmu"
    if kind == "not a zip":
        bad.write_text("this is not an FMU\n")
    elif kind == "truncated":
        bad.write_bytes((fmus / "ROVPlant.fmu").read_bytes()[:4000])
    elif kind == "binary not loadable":
        bad = corrupt_binary(fmus / "ROVPlant.fmu", tmp_path / "corrupt")
    p = cosim(*run_args(fmus, tmp_path / "out", plant=bad))
    assert_clear_failure(p, "ROVPlant" if kind != "binary not loadable" else "plant")


@pytest.mark.parametrize("which, fail_at", [("plant", 5.0), ("controller", 3.0)])
def test_fmi2error_mid_run_stops_with_the_time_and_keeps_partial_results(fmus: Path, tmp_path: Path,
                                                                        which: str, fail_at: float) -> None:
    name = {"plant": "ROVPlant", "controller": "ROVController"}[which]
    calls = tmp_path / "calls.log"
    broken = failing_fmu(fmus / f"{name}.fmu", tmp_path / "broken", fail_at, call_log=calls)
    out = tmp_path / "out"
    p = cosim(*run_args(fmus, out, **{which: broken}))
    line = assert_clear_failure(p, which, f"t={fail_at:g}")
    assert "fmi2Error" in line
    # after fmi2Error the master stops calling the FMU (no second step, no fmi2Terminate, which the
    # FMI 2.0 state machine forbids in the Error state) but still frees it, once
    events = [ln.split()[0] for ln in calls.read_text().splitlines()]
    assert events[-2:] == ["dostep-error", "free"], events
    # before it, the scenario check's scratch instance (cosim.validate: one step from t=0) ended cleanly
    assert events[:-2] in ([], ["terminate", "free"]), events
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    times = [float(r["time"]) for r in rows]
    assert times[0] == 0.0 and abs(times[-1] - fail_at) < 1e-9, (times[:2], times[-2:])
    assert all(b > a for a, b in zip(times, times[1:]))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False and summary["stopped_in"] == which
    assert summary["t_end_s"] == pytest.approx(fail_at)


def _ssp_with_changed_plant_description(ssp: Path, out: Path, change: str) -> Path:
    """Copy of `ssp` whose resources/ROVPlant.fmu has an edited modelDescription.xml."""
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for n in zin.namelist():
            data = zin.read(n)
            if n.endswith("ROVPlant.fmu"):
                buf = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(data)) as fin, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as f2:
                    for m in fin.namelist():
                        d = fin.read(m)
                        if m == "modelDescription.xml":
                            t = d.decode()
                            if change == "variable renamed":
                                t2 = t.replace('name="x"', 'name="x_pos"', 1)
                            else:
                                t2 = re.sub(r'guid="\{[^}]*\}"', 'guid="{11111111-2222-3333-4444-555555555555}"', t, count=1)
                            assert t2 != t
                            d = t2.encode()
                        f2.writestr(m, d)
                data = buf.getvalue()
            zout.writestr(n, data)
    return out


@pytest.mark.parametrize("change, mention", [("variable renamed", "'x'"), ("GUID changed", "plant")])
def test_model_description_not_matching_the_ssp_is_one_clear_error(fmus: Path, tmp_path: Path,
                                                                  change: str, mention: str) -> None:
    ssp = tmp_path / "rov_system.ssp"
    p = cosim("pack-ssp", "--fmus", fmus, "--output", ssp, "-q")
    assert p.returncode == 0, p.stderr
    bad = _ssp_with_changed_plant_description(ssp, tmp_path / "bad.ssp", change)
    p = cosim("run", "--ssp", bad, "--stop", "1", "--out", tmp_path / "out", "--no-plots", "-q")
    assert_clear_failure(p, mention)


_MUTATE = r"""
import contextlib, io, json, random, re, sys
from pathlib import Path
from cosim.cli import main

base = Path(sys.argv[1]).read_text().splitlines()
out = Path(sys.argv[2])
tokens = ['"x"', "true", "-1", "nan", "inf", "-inf", "1e308", "[]", "{a = 1}", "0", "-0.0", '"stuck"',
          "3", "99", "1.5", '"incipient"', "[1, 2]", '""', "-1e-300", "5"]
rng = random.Random(20261212)
results = []
for n in range(300):
    lines = list(base)
    for _ in range(rng.randint(1, 3)):
        i = rng.choice([k for k, ln in enumerate(lines) if re.match(r"^\w+\s*=", ln)])
        r = rng.random()
        if r < 0.7:
            lines[i] = lines[i].split("=")[0] + "= " + rng.choice(tokens)
        elif r < 0.85:
            lines[i] = "bogus_key " + lines[i][lines[i].index("="):]
        else:
            del lines[i]
    path = out / f"s{n}.toml"
    path.write_text("\n".join(lines) + "\n")
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(["validate", "--no-fmus", "--scenario", str(path), "-q"])
        except SystemExit as e:  # argparse
            rc = e.code
        except Exception as e:  # a traceback is what the test is looking for
            rc, err = "exception", io.StringIO(f"Traceback: {type(e).__name__}: {e}")
    results.append({"file": str(path), "rc": rc, "err": err.getvalue()})
print(json.dumps(results))
"""


def test_mutated_scenarios_get_a_verdict_never_a_traceback(tmp_path: Path) -> None:
    """300 seeded random mutations of the paper scenario (values of the wrong type, NaN/inf/huge,
    unknown keys, dropped lines) through `rov-cosim validate --no-fmus`, in one child process: each
    is accepted (0) or refused as a usage error (2) with one error line, never a traceback."""
    script = tmp_path / "mutate.py"
    script.write_text(_MUTATE)
    p = subprocess.run([sys.executable, str(script), str(ROOT / "cosim" / "data" / "paper.toml"), str(tmp_path)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    results = json.loads(p.stdout)
    for r in results:
        assert r["rc"] in (0, 2), (r, Path(r["file"]).read_text())
        assert "Traceback" not in r["err"] and r["err"].count("rov-cosim: error") <= 1, r
    verdicts = {rc: sum(r["rc"] == rc for r in results) for rc in (0, 2)}
    assert verdicts[0] > 0 and verdicts[2] > 0, verdicts  # both occur: the mutations bite


def _paper_with(tmp_path: Path, key: str, value: str, extra: str = "") -> Path:
    """The shipped paper scenario with one `key = ...` line replaced (the findings' sed reproducers)."""
    text = (ROOT / "cosim" / "data" / "paper.toml").read_text()
    text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    assert n == 1, key
    path = tmp_path / f"{key}.toml"
    path.write_text(text + extra)
    return path


@pytest.mark.parametrize("command", ["run", "validate"])
def test_stop_1e308_is_refused_up_front_as_a_scenario_error(fmus: Path, tmp_path: Path, command: str) -> None:
    """Finding M1: stop = 1e308 passed validation and `run` died with an OverflowError traceback
    sizing the time grid. The paper scenario gives no step, so the horizon is checked in steps of
    the controller FMU's default step as soon as it is known: one line naming the file and the
    key, exit 2 (invalid scenario), and nothing written."""
    sc = _paper_with(tmp_path, "stop", "1e308")
    out = tmp_path / "out"
    args = ["--plant", fmus / "ROVPlant.fmu", "--controller", fmus / "ROVController.fmu", "--scenario", sc]
    p = cosim(command, *args, *(["--out", out, "--no-plots"] if command == "run" else []))
    line = assert_clear_failure(p, str(sc), "[experiment] stop - start = 1e+308 s", "limit is 1000000",
                                "DefaultExperiment")
    assert p.returncode == 2, line
    assert not out.exists()


def test_integer_override_beyond_a_c_int_is_refused_not_wrapped(fmus: Path, tmp_path: Path) -> None:
    """[plant] fault_thruster = 2**32 + 2 went through ctypes' c_int as 2 (a fault on T2 nobody
    asked for); a fractional value was truncated. Both are refused naming the key, exit 2."""
    for value in (str(2**32 + 2), "2.5"):
        sc = tmp_path / "override.toml"
        sc.write_text(f"[plant]\nfault_thruster = {value}\n")
        p = cosim("validate", "--plant", fmus / "ROVPlant.fmu", "--controller", fmus / "ROVController.fmu",
                  "--scenario", sc)
        line = assert_clear_failure(p, str(sc), "[plant] fault_thruster is an Integer", value)
        assert p.returncode == 2, line


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_phi0_1e308_writes_summary_and_report_without_a_traceback(fmus: Path, tmp_path: Path) -> None:
    """Finding M2: with phi0 = 1e308 the yaw error is not finite in degrees (None in the summary)
    and writing the results died in summarize (TypeError comparing None), so summary.json was
    never written. Whether the FMUs stop at t=0 or carry on with the huge heading, the run now
    writes all its outputs, and the exit code and message follow the run's outcome."""
    sc = _paper_with(tmp_path, "phi0", "1e308")
    out = tmp_path / "out"
    p = cosim("run", "--plant", fmus / "ROVPlant.fmu", "--controller", fmus / "ROVController.fmu",
              "--scenario", sc, "--out", out)  # with the figures: they are fed the same values
    assert "Traceback" not in p.stderr and "Warning" not in p.stderr, p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert (out / "report.md").is_file()
    rows = _csv_rows(out / "results.csv")
    assert float(rows[0]["time"]) == 0.0 and float(rows[0]["plant.phi"]) == 1e308
    assert summary["errors_pre_fault"]["phi_deg"] is None      # 1e308 rad is inf degrees, or no window
    assert summary["checks"]["pre_fault_within_tolerance"] is not True
    if summary["completed"]:
        assert p.returncode == 0, p.stderr
        assert "phi n/a deg" in p.stdout, p.stdout
    else:
        line = assert_clear_failure(p, summary["stopped_in"], "partial results written")
        assert p.returncode == 1, line


@pytest.mark.parametrize("key, fmu", [("x0", "controller"), ("y_dot0", "plant")])
def test_a_run_stopped_at_its_first_step_writes_its_initial_row_and_the_reason(fmus: Path, tmp_path: Path,
                                                                              key: str, fmu: str) -> None:
    """x0 = 1e308 makes the controller's initial commands NaN (it answers fmi2Error at t=0);
    y_dot0 = 1e308 makes the plant's first fmi2DoStep non-finite (fmi2Error). Either way: exit
    1, one line naming the FMU and t=0, results.csv with the initial row only, summary.json with
    completed=false, the FMU, the time and the reason, and no verdict on a fault never reached."""
    sc = _paper_with(tmp_path, key, "1e308")
    out = tmp_path / "out"
    fmu_args = ["--plant", fmus / "ROVPlant.fmu", "--controller", fmus / "ROVController.fmu", "--scenario", sc]
    # the check before the run (cosim.validate) lets the FMUs refuse it: exit 2, their reason, nothing written
    p = cosim("run", *fmu_args, "--out", out)
    line = assert_clear_failure(p, str(sc), "refuses it")
    assert p.returncode == 2 and not out.exists(), line
    # without that check the run itself stops at its first step
    p = cosim("run", *fmu_args, "--out", out, "--no-validate")
    line = assert_clear_failure(p, f"stopped in {fmu} at t=0 s", "fmi2Error", str(out))
    assert p.returncode == 1, line
    rows = _csv_rows(out / "results.csv")
    assert len(rows) == 1 and float(rows[0]["time"]) == 0.0, rows
    assert float(rows[0][f"plant.{key[:-1]}"]) == 1e308
    s = json.loads((out / "summary.json").read_text())
    assert (s["completed"], s["stopped_in"], s["t_end_s"], s["steps"]) == (False, fmu, 0.0, 0)
    assert s["stop_reason"].startswith(f"stopped in {fmu} at t=0 s after 0 of 15000 steps: {fmu}: fmi2")
    assert {k: s["checks"][k] for k in ("pre_fault_within_tolerance", "detected_within_deadline",
                                        "isolated_correct_thruster", "recovered_within_tolerance")} == \
        dict.fromkeys(("pre_fault_within_tolerance", "detected_within_deadline", "isolated_correct_thruster",
                       "recovered_within_tolerance"))
    assert s["stop_reason"] in (out / "report.md").read_text()


def test_summary_of_non_finite_values_is_json_with_known_failures_kept() -> None:
    """summarize() on a recorded run whose yaw is 1e308 rad (inf in degrees) and whose x misses
    the set point by 0.5 m: the yaw figures are null, the window still fails on x (a known error
    beyond tolerance is a verdict), and the summary is strict JSON (no NaN/Infinity)."""
    import numpy as np

    from cosim.master import RunResult
    from cosim.results import summarize
    from cosim.scenario import load_scenario

    sc = load_scenario()
    t = np.arange(0.0, 150.0 + 0.5, 1.0)
    cols = {"plant.x": np.full_like(t, sc.x_ref + 0.5), "plant.y": np.full_like(t, sc.y_ref),
            "plant.phi": np.full_like(t, 1e308)}
    r = RunResult(t, cols, len(t) - 1, len(t) - 1, "gauss-seidel", ["controller", "plant"], 1.0, 0.1)
    s = summarize(r, sc)
    assert s["errors_pre_fault"]["x_m"] == pytest.approx(0.5) and s["errors_pre_fault"]["phi_deg"] is None
    assert s["checks"]["pre_fault_within_tolerance"] is False
    assert s["checks"]["recovered_within_tolerance"] is False
    json.dumps(s, allow_nan=False)
    cols["plant.x"] = np.full_like(t, sc.x_ref)       # x and y on the set point, yaw unknown: undecided
    assert summarize(r, sc)["checks"]["pre_fault_within_tolerance"] is None
