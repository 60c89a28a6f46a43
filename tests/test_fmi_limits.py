"""FMI-level limits the fuzzer found (notes/hardening-findings.md H1, H3): a garbage step size must be
refused by the plant instead of hanging the importer, and huge-but-finite inputs must never give the
controller's non-finite outputs with fmi2OK.

Every scenario runs in a child process (this file run as a script) with a timeout, so a regression
to the old hang fails the test instead of freezing the suite.  The child drives the FMU through
fmpy exactly as an importer would and reports statuses, log messages and outputs as JSON."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from fmi_support import Instance, extract, fmu_path  # noqa: E402

DBL_MAX = sys.float_info.max
# Generous: a scenario takes well under a second; only a hang (the old H1 behaviour) gets near it.
CHILD_TIMEOUT_S = 60.0
CONTROLLER_INPUTS = ("x", "y", "phi", "x_ref", "y_ref", "phi_ref")
HUGE = (DBL_MAX, -DBL_MAX, 1e300, -1e300)
H = 0.01


# ---- child side -----------------------------------------------------------------------------------

def _call(inst: Instance, fn: Any, *args: Any, **kwargs: Any) -> dict[str, Any]:
    """Call an fmpy method; status 'ok' or 'error' with the error messages logged by the call."""
    inst.log.clear()
    try:
        value = fn(*args, **kwargs)
        return {"status": "ok", "errors": inst.log.errors(), "value": value}
    except Exception as exc:  # fmpy raises FMICallException on fmi2Error
        return {"status": "error", "errors": inst.log.errors(), "exception": f"{type(exc).__name__}: {exc}"}


def _real_outputs(inst: Instance) -> list[str]:
    return [v.name for v in inst.md.modelVariables if v.causality == "output" and v.type == "Real"]


def _read_outputs(inst: Instance) -> dict[str, Any]:
    names = _real_outputs(inst)
    r = _call(inst, inst.get, *names)
    return {"status": r["status"], "errors": r["errors"],
            "values": dict(zip(names, r["value"])) if r["status"] == "ok" else None}


def _plant_huge_step(unzip: Path, h: float) -> dict[str, Any]:
    inst = Instance(unzip, name="plant")
    inst.init()
    out: dict[str, Any] = {"step": _call(inst, inst.fmu.doStep, 0.0, h)}
    out["step_again"] = _call(inst, inst.fmu.doStep, 0.0, H)
    out["x_after"] = _call(inst, inst.get, "x", "x_dot")
    out["reset"] = _call(inst, inst.fmu.reset)
    inst.init(T1=1000.0)
    out["step_after_reset"] = _call(inst, inst.fmu.doStep, 0.0, H)
    out["x_dot_after_reset"] = inst.get1("x_dot")
    inst.free()
    return out


def _plant_tiny_h_max(unzip: Path, h_max: float) -> dict[str, Any]:
    inst = Instance(unzip, name="plant")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    out: dict[str, Any] = {"set": _call(inst, inst.set, **{"h_max": h_max})}
    out["h_max_read"] = inst.get1("h_max")
    out["exit"] = _call(inst, inst.fmu.exitInitializationMode)
    # never step with an accepted tiny h_max: that is the hang this guards against
    inst.free()
    return out


def _controller_init(unzip: Path, phase: str, values: dict[str, float]) -> dict[str, Any]:
    """Set the inputs before fmi2EnterInitializationMode ('before'), in initialization mode
    ('init_mode'), in initialization mode after an output was read ('after_get': the model is then
    already built), or after fmi2ExitInitializationMode ('after_exit', before the first step)."""
    inst = Instance(unzip, name="ctrl")
    out: dict[str, Any] = {}
    if phase == "before":
        out["set"] = _call(inst, inst.set, **values)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    if phase == "after_get":
        out["get_in_init"] = _read_outputs(inst)
    if phase in ("init_mode", "after_get"):
        out["set"] = _call(inst, inst.set, **values)
    out["exit"] = _call(inst, inst.fmu.exitInitializationMode)
    if phase == "after_exit":
        out["set"] = _call(inst, inst.set, **values)
    out["outputs"] = _read_outputs(inst)
    out["step"] = _call(inst, inst.fmu.doStep, 0.0, H)
    if out["step"]["status"] == "ok":
        out["outputs_after_step"] = _read_outputs(inst)
    inst.free()
    return out


def _controller_steps(unzip: Path, values: dict[str, float]) -> dict[str, Any]:
    """A nominal first step, then three steps with the huge inputs."""
    inst = Instance(unzip, name="ctrl")
    inst.init()
    out: dict[str, Any] = {"first": _call(inst, inst.fmu.doStep, 0.0, H), "steps": []}
    inst.set(**values)
    for k in range(1, 4):
        r = _call(inst, inst.fmu.doStep, k * H, H)
        r["outputs"] = _read_outputs(inst)
        out["steps"].append(r)
        if r["status"] != "ok":
            break
    inst.free()
    return out


def _child(argv: list[str]) -> None:
    scenario, unzip, args = argv[0], Path(argv[1]), json.loads(argv[2])
    fns = {"plant_huge_step": _plant_huge_step, "plant_tiny_h_max": _plant_tiny_h_max,
           "controller_init": _controller_init, "controller_steps": _controller_steps}
    results = [fns[scenario](unzip, *a) for a in args]
    # NaN/inf as JSON's non-standard literals: that is exactly what the parent looks for
    print(json.dumps(results, default=repr))


# ---- parent side ----------------------------------------------------------------------------------

def run_child(scenario: str, unzip: Path, args: list[list[Any]]) -> list[dict[str, Any]]:
    """Run the scenario once per argument list in one child process; fail (not hang) on a timeout."""
    cmd = [sys.executable, str(Path(__file__).resolve()), scenario, str(unzip), json.dumps(args)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{scenario} {args}: no answer within {CHILD_TIMEOUT_S} s: the FMU hangs")
    assert proc.returncode == 0, f"{scenario} child failed (rc {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(results) == len(args)
    return results


@pytest.fixture(scope="module")
def plant_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path("ROVPlant"), tmp_path_factory.mktemp("limits") / "ROVPlant")


@pytest.fixture(scope="module")
def ctrl_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path("ROVController"), tmp_path_factory.mktemp("limits") / "ROVController")


def _one_error(r: dict[str, Any], what: str) -> str:
    assert r["status"] == "error", f"{what}: expected fmi2Error, got {r}"
    assert r["errors"], f"{what}: fmi2Error without a logged reason"
    return "\n".join(r["errors"])


def _all_finite(values: dict[str, float]) -> bool:
    return all(math.isfinite(v) for v in values.values())


# ---- H1: the plant refuses a step it cannot take in reasonable time --------------------------------

def test_huge_step_is_refused_with_the_sub_step_count_and_the_instance_is_in_error(plant_dir: Path) -> None:
    [r] = run_child("plant_huge_step", plant_dir, [[1e300]])
    msg = _one_error(r["step"], "doStep(0, 1e300)")
    assert "step h = 1e+300 s needs 1e+303 RK4 sub-steps of h_max = 0.001 s (limit 1e+07); refused" in msg, msg
    assert "overflows" not in msg and "non-finite" not in msg, msg
    # fmi2Error: the layer's Error state refuses stepping, keeps values readable, allows fmi2Reset
    again = _one_error(r["step_again"], "doStep after the refused step")
    assert "illegal call sequence" in again and "Error" in again, again
    assert r["x_after"]["status"] == "ok" and r["x_after"]["value"] == [0.0, 0.0], r["x_after"]
    assert r["reset"]["status"] == "ok", r["reset"]
    assert r["step_after_reset"]["status"] == "ok", r["step_after_reset"]
    # the instance really integrates again: 1000 N on T1 accelerates it (a = F cos(pi/4)/p1 > 0)
    assert 1e-3 < r["x_dot_after_reset"] < 1e-2, r["x_dot_after_reset"]


# DBL_MAX / h_max overflows the count itself: still refused, "inf" sub-steps
@pytest.mark.parametrize("h, n_text", [(DBL_MAX, "inf"), (1e5, "1e+08"), (10000.001, "10000001")])
def test_any_step_beyond_1e7_sub_steps_is_refused(plant_dir: Path, h: float, n_text: str) -> None:
    [r] = run_child("plant_huge_step", plant_dir, [[h]])
    msg = _one_error(r["step"], f"doStep(0, {h})")
    assert f"needs {n_text} RK4 sub-steps of h_max = 0.001 s (limit 1e+07); refused" in msg, msg


def test_a_long_step_within_the_cap_is_still_taken(plant_dir: Path) -> None:
    """The cap refuses garbage, not long steps: 100 s (1e5 sub-steps) integrates as before."""
    [r] = run_child("plant_huge_step", plant_dir, [[100.0]])
    assert r["step"]["status"] == "ok", r["step"]


@pytest.mark.parametrize("h_max", [4.9e-324, 1e-10, 0.5e-9])
def test_tiny_h_max_never_reaches_a_step(plant_dir: Path, h_max: float) -> None:
    """h_max > 0 used to be the only check, so 4.9e-324 made every step run for ever.  The FMU's
    declared minimum refuses it at fmi2SetReal; should a value get past that, the plant's own bound
    (rov_plant_check_params, h_max >= 1e-9 s) refuses it at fmi2ExitInitializationMode."""
    [r] = run_child("plant_tiny_h_max", plant_dir, [[h_max]])
    if r["set"]["status"] == "error":
        assert any("h_max" in m for m in r["set"]["errors"]), r["set"]
        assert r["h_max_read"] == 1e-3, "a refused value must not be stored"
        assert r["exit"]["status"] == "ok", r["exit"]
    else:
        msg = _one_error(r["exit"], f"exitInitializationMode with h_max = {h_max}")
        assert "h_max" in msg and "must be >= 1e-09 s" in msg, msg


# ---- H3: huge-but-finite controller inputs ----------------------------------------------------------

def _check_init_case(name: str, value: float, r: dict[str, Any]) -> bool:
    """The contract for one case; True if the FMU refused it."""
    what = f"{name} = {value!r} ({r})"
    assert r["set"]["status"] == "ok", f"a finite input must be settable: {what}"
    if r["exit"]["status"] == "ok":
        outs = r["outputs"]
        assert outs["status"] == "ok" and _all_finite(outs["values"]), f"fmi2OK with non-finite outputs: {what}"
        if r["step"]["status"] == "ok":
            assert _all_finite(r["outputs_after_step"]["values"]), f"step gave non-finite outputs: {what}"
        else:
            assert r["step"]["errors"], f"step refused without a reason: {what}"
        return False
    msg = _one_error(r["exit"], f"exitInitializationMode, {what}")
    assert f"initial command not finite: input {name} = {value:g} " in msg, msg
    assert r["outputs"]["status"] == "ok" or r["outputs"]["errors"], what
    assert "illegal call sequence" in " ".join(r["step"]["errors"]), f"stepped after fmi2Error: {what}"
    return True


@pytest.mark.parametrize("phase", ["before", "init_mode"])
def test_huge_initial_inputs_give_an_error_naming_the_input_or_finite_outputs(ctrl_dir: Path, phase: str) -> None:
    cases = [(name, v) for name in CONTROLLER_INPUTS for v in HUGE]
    results = run_child("controller_init", ctrl_dir, [[phase, {name: v}] for name, v in cases])
    refused = {case for case, r in zip(cases, results) if _check_init_case(*case, r)}
    # the fuzzer's case (x = DBL_MAX) and its relatives overflow eq. (7) and must be refused
    assert {("x", DBL_MAX), ("x", -DBL_MAX), ("y", DBL_MAX), ("y", -DBL_MAX)} <= refused, refused


def test_the_fuzzer_reproducer_x_dbl_max_before_init(ctrl_dir: Path) -> None:
    [r] = run_child("controller_init", ctrl_dir, [["before", {"x": DBL_MAX}]])
    msg = _one_error(r["exit"], "exitInitializationMode with x = DBL_MAX")
    assert "initial command not finite: input x = 1.79769e+308 m" in msg, msg


def test_inputs_overflowing_only_together_are_both_named(ctrl_dir: Path) -> None:
    [r] = run_child("controller_init", ctrl_dir, [["before", {"x": 1e300, "x_ref": -DBL_MAX}]])
    msg = _one_error(r["exit"], "exitInitializationMode with x = 1e300, x_ref = -DBL_MAX")
    assert "initial command not finite: inputs x = 1e+300 m, x_ref = -1.79769e+308 m" in msg, msg


@pytest.mark.parametrize("phase", ["after_get", "after_exit"])
def test_huge_inputs_set_after_the_model_is_built_never_give_non_finite_outputs(ctrl_dir: Path,
                                                                                 phase: str) -> None:
    """Inputs set once the controller is built (an output read in initialization mode, or after
    fmi2ExitInitializationMode before the first step) re-initialise the command.  Any read of a
    non-finite output is fmi2Error, and the first step names the input."""
    cases = [(name, v) for name in ("x", "y") for v in (DBL_MAX, -DBL_MAX)]
    results = run_child("controller_init", ctrl_dir, [[phase, {name: v}] for name, v in cases])
    for (name, value), r in zip(cases, results):
        what = f"{phase}, {name} = {value!r}: {r}"
        if phase == "after_get":
            assert r["get_in_init"]["status"] == "ok" and _all_finite(r["get_in_init"]["values"]), what
        for key in ("outputs", "outputs_after_step"):
            outs = r.get(key)
            if outs is not None and outs["status"] == "ok":
                assert _all_finite(outs["values"]), f"fmi2OK with non-finite {key}: {what}"
            elif outs is not None:
                assert outs["errors"], what
        assert r["step"]["status"] == "error", f"stepped on with a non-finite command: {what}"
        if r["exit"]["status"] == "ok":
            # the model itself tells which input: the first step names it
            msg = "\n".join(r["step"]["errors"])
            assert f"initial command not finite: input {name} = {value:g} m" in msg, msg
        else:
            assert r["exit"]["errors"], what


@pytest.mark.parametrize("name", CONTROLLER_INPUTS)
def test_huge_inputs_during_stepping_give_an_error_or_finite_outputs(ctrl_dir: Path, name: str) -> None:
    results = run_child("controller_steps", ctrl_dir, [[{name: v}] for v in HUGE])
    for value, r in zip(HUGE, results):
        assert r["first"]["status"] == "ok", r["first"]
        for k, step in enumerate(r["steps"]):
            what = f"{name} = {value!r}, step {k + 1}: {step}"
            if step["status"] == "ok":
                outs = step["outputs"]
                assert outs["status"] == "ok" and _all_finite(outs["values"]), f"fmi2OK, non-finite: {what}"
            else:
                msg = _one_error(step, what)
                assert "not finite" in msg or "non-finite" in msg, msg
    # x = 1e300 after a step: the observer's correction L2 (x - x_pred) overflows; refused, named
    if name == "x":
        step = results[2]["steps"][0]
        msg = _one_error(step, "x = 1e300 after the first step")
        assert "non-finite" in msg and "x = 1e+300" in msg, msg


if __name__ == "__main__":
    _child(sys.argv[1:])
