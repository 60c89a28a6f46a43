"""Scenario files: the shipped paper scenario, and up-front validation with one clear error line."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.errors import ScenarioError
from cosim.scenario import MAX_STEPS, PARAMETERS, default_scenario_path, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_paper_scenario_is_section_v() -> None:
    sc = load_scenario()
    assert default_scenario_path().name == "paper.toml"
    assert (sc.x_ref, sc.y_ref) == (1.0, 1.0) and math.isclose(sc.set_point[2], math.radians(30))
    assert (sc.Vcx, sc.Vcy) == (0.1, 0.1)
    assert sc.perturbation == pytest.approx(0.10) and sc.perturbed == PARAMETERS
    assert (sc.fault.thruster, sc.fault.type, sc.fault.time, sc.fault.value) == (2, "stuck", 70.0, 2000.0)
    assert (sc.start, sc.stop, sc.exchange) == (0.0, 150.0, "gauss-seidel")
    assert sc.step is None  # taken from the controller FMU's DefaultExperiment
    assert all(v == 0.0 for v in sc.initial.values()) and len(sc.initial) == 6


def test_parameters_perturb_plant_only() -> None:
    sc = load_scenario()
    nominal = {p: float(i) for i, p in enumerate(PARAMETERS, start=1)}
    params = sc.parameters(nominal)
    for p, v in nominal.items():
        assert params["plant"][p] == pytest.approx(1.1 * v, rel=1e-12)
        assert p not in params["controller"]
    assert params["plant"]["fault_thruster"] == 2 and params["plant"]["fault_type"] == 1
    assert params["plant"]["fault_value"] == 2000.0 and params["plant"]["fault_time"] == 70.0
    assert params["controller"]["phi_ref"] == pytest.approx(math.radians(30))


def test_dead_thruster_is_stuck_at_zero() -> None:
    sc = parse_scenario('[fault]\nthruster = 3\ntype = "dead"\ntime = 20.0\n')
    p = sc.parameters({k: 1.0 for k in PARAMETERS})["plant"]
    assert (p["fault_thruster"], p["fault_type"], p["fault_value"]) == (3, 1, 0.0)


@pytest.mark.parametrize("text, words", [
    ("[faults]\nthruster = 1\n", ["unknown key 'faults'"]),
    ("[fault]\nthrster = 1\n", ["[fault]", "unknown key 'thrster'"]),
    ("[experiment]\nstop = \"150\"\n", ["[experiment]", "stop must be a number"]),
    ("[fault]\nthruster = 2.0\n", ["thruster must be an integer"]),
    ("[fault]\nthruster = 5\n", ["thruster must be 0 (none) or 1..4"]),
    ("[experiment]\nstep = -0.01\n", ["step must be > 0"]),
    ("[experiment]\nstep = 0.03\nstop = 1.0\n", ["not a whole number of steps"]),
    ("[experiment]\nstart = 10.0\nstop = 5.0\n", ["must be after start"]),
    ("[experiment]\nexchange = \"sideways\"\n", ["exchange must be one of"]),
    ("[perturbation]\nrelative = -1.5\n", ["relative must be > -1"]),
    ("[perturbation]\nparameters = [\"p10\"]\n", ["'p10' is not one of p1..p9"]),
    ("[fault]\nthruster = 1\ntype = \"incipient\"\ntau = 0.0\n", ["tau must be > 0"]),
    ("[plant]\np1 = \"heavy\"\n", ["[plant]", "p1 must be a number"]),
    ("this is not toml", ["not valid TOML"]),
    # impossible horizons, refused before the master sizes a buffer of (stop - start) / step rows
    ("[experiment]\nstop = 1e308\nstep = 0.01\n", ["[experiment]", "stop - start = 1e+308 s",
                                                    "more than 1.8e+308 steps", "limit is 1000000"]),
    ("[experiment]\nstart = -1e308\nstop = 1e308\n", ["[experiment]", "stop - start", "not a finite number"]),
    ("[experiment]\nstep = 1e-300\n", ["[experiment]", "1.5e+302 steps of 1e-300 s", "limit is 1000000"]),
    ("[experiment]\nstep = 5e-324\n", ["[experiment]", "more than 1.8e+308 steps"]),
    ("[experiment]\nstop = 10000.01\nstep = 0.01\n", ["1000001 steps of 0.01 s", "limit is 1000000"]),
    ("[experiment]\nstep = 200.0\n", ["[experiment]", "step (200 s) is longer than stop - start (150 s)"]),
    ("[experiment]\nstart = 1e13\nstop = 1.0000000001e13\nstep = 0.01\n", ["[experiment]", "too small to be resolved"]),
    ("[experiment]\nstop = 1" + "0" * 400 + "\n", ["[experiment]", "stop is too large (401 digits"]),
    ("[plant]\nh_max = 1" + "0" * 400 + "\n", ["[plant]", "h_max is too large"]),
    ("[plant]\nh_max = inf\n", ["[plant]", "h_max must be finite"]),
    ("[fault]\ntime = 1" + "0" * 5000 + "\n", ["not valid TOML", "4300 digits"]),  # tomllib's int() limit
])
def test_invalid_scenarios_name_the_problem(text: str, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(text, "bad.toml")
    msg = str(ei.value)
    assert msg.startswith("scenario bad.toml: ")
    for w in words:
        assert w in msg
    assert "\n" not in msg


def test_cli_rejects_bad_scenario_with_exit_2_and_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[fault]\nthruster = 9\n")
    p = subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "thruster must be 0 (none) or 1..4" in lines[0]
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "o").exists()  # validated before anything runs


def test_cli_validate_scenario_only() -> None:
    p = subprocess.run([sys.executable, "-m", "cosim", "validate", "--no-fmus"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "paper.toml: ok" in p.stdout


def test_horizon_limit_is_max_steps_exactly() -> None:
    """MAX_STEPS steps are a run; one more is refused, also through with_overrides (--stop, --step)."""
    sc = parse_scenario(f"[experiment]\nstep = 0.01\nstop = {MAX_STEPS * 0.01!r}\n", "long.toml")
    assert round((sc.stop - sc.start) / sc.step) == MAX_STEPS
    with pytest.raises(ScenarioError, match=r"long.toml \(command line\): \[experiment\] .* 1000001 steps"):
        sc.with_overrides(stop=(MAX_STEPS + 1) * 0.01)
    with pytest.raises(ScenarioError, match="stop must be finite"):
        sc.with_overrides(stop=math.inf)
    with pytest.raises(ScenarioError, match="step must be finite"):
        sc.with_overrides(step=math.nan)
    assert sc.with_overrides(stop=150.0).stop == 150.0


def test_perturbation_that_overflows_a_parameter_names_it() -> None:
    sc = parse_scenario("[perturbation]\nrelative = 1e308\nparameters = [\"p3\"]\n", "big.toml")
    with pytest.raises(ScenarioError, match=r"big.toml: \[perturbation\] relative = 1e\+308 makes p3 = 20 \* "):
        sc.parameters({p: 20.0 for p in PARAMETERS})
