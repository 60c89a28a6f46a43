"""build/ROVController.fmu as a standalone FMI 2.0 Co-Simulation FMU: what an importer relies on.

Validation, outputs right after initialization (the command for the start inputs, so Jacobi engines
have a valid first command), refusal of bad parameters/inputs/steps with fmi2Error and a logged
reason, FMU state get/set and serialization replaying bit for bit, reset, independent instances,
and the events it logs.  The closed-loop behaviour is tests/test_controller_closed_loop.py.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from fmi_support import Instance, expect_error, extract, fmu_path

MODEL = "ROVController"
H = 0.01
OUTS = ("T1", "T2", "T3", "T4", "xi1", "xi2", "xi3", "s1", "s2", "s3", "t_detect", "t_isolate",
        "fault_estimate", "isolation_confidence", "d_hat1", "d_hat2", "d_hat3")


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path(MODEL), tmp_path_factory.mktemp("ctrl") / "fmu")


@pytest.fixture
def inst(unzipped: Path):
    i = Instance(unzipped, name="controller")
    yield i
    i.free()


def _measurement(t: float, fault_at: float) -> tuple[float, float, float]:
    """A made-up measurement: at rest on the set point, then from fault_at the drift a stuck
    thruster T2 (+1500 N) would cause (its signature: along phi - a, positive yaw)."""
    phi0 = math.radians(30.0)
    if t <= fault_at:
        return 1.0, 1.0, phi0
    q = 0.5 * (t - fault_at) ** 2
    return (1.0 + q * 1500.0 * math.cos(phi0 - math.pi / 4) / 3000.0,
            1.0 + q * 1500.0 * math.sin(phi0 - math.pi / 4) / 3000.0,
            phi0 + q * 1500.0 * 0.919 / 1000.0)


def _drive(inst: Instance, t0: float, n: int, fault_at: float = 1e9) -> list[list[float]]:
    """Feed the made-up measurement open loop and record the outputs at every point."""
    rows = []
    for k in range(n):
        t = t0 + k * H
        x, y, phi = _measurement(t, fault_at)
        inst.set(x=x, y=y, phi=phi)
        inst.fmu.doStep(t, H)
        rows.append(inst.get(*OUTS))
    return rows


def test_fmpy_validation_finds_no_problems() -> None:
    assert validate_fmu(str(fmu_path(MODEL))) == []


def test_fmutool_check_passes() -> None:
    exe = Path(sys.executable).parent / "fmutool"
    if not exe.exists():
        pytest.skip("fmu-manipulation-toolbox not installed")
    res = subprocess.run([str(exe), "-input", str(fmu_path(MODEL)), "-check"], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_interface_names_of_the_design_contract(unzipped: Path) -> None:
    inst = Instance(unzipped)
    try:
        v = inst.vars
        for name in ("x", "y", "phi", "x_ref", "y_ref", "phi_ref"):
            assert v[name].causality == "input"
        for name in ("T1", "T2", "T3", "T4", "xi1", "xi2", "xi3", "s1", "s2", "s3", "fault_detected",
                     "fault_thruster", "t_detect", "t_isolate", "fault_estimate", "isolation_confidence"):
            assert v[name].causality == "output", name
        assert v["fault_detected"].type == "Boolean" and v["fault_thruster"].type == "Integer"
        assert [float(v[n].start) for n in ("x_ref", "y_ref", "phi_ref")] == [1.0, 1.0, math.radians(30.0)]
        for name in ("p1", "p9", "Vcx", "Vcy", "d_a", "T_max", "lambda1", "rho3", "q_dist1", "width2",
                     "detect_kappa", "redundant_thruster", "T_redundant", "fdi_enabled", "reconfig_enabled"):
            assert v[name].causality == "parameter", name
        assert float(v["T_redundant"].start) == 500.0 and int(v["redundant_thruster"].start) == 1
        assert all(mv.description for mv in inst.md.modelVariables)
        assert all(mv.unit for mv in inst.md.modelVariables if mv.type == "Real"), "a Real without unit"
    finally:
        inst.free()


def test_outputs_after_initialization_are_the_first_command(inst: Instance) -> None:
    inst.init()
    T = inst.get("T1", "T2", "T3", "T4")
    assert T[0] == 500.0                                     # redundant thruster held
    assert all(abs(t) <= 3000.0 for t in T) and T != [500.0, 0.0, 0.0, 0.0]
    assert inst.get("t_detect", "t_isolate") == [-1.0, -1.0]
    assert inst.get("fault_thruster", "fault_detected") == [0, False]
    # inputs set after initialization (same t0) give the command for those inputs
    inst.set(x=1.0, y=1.0, phi=math.radians(30.0))
    T_at_ref = inst.get("T1", "T2", "T3", "T4")
    assert T_at_ref != T and abs(sum(x * s for x, s in zip(T_at_ref, (1, -1, -1, 1))) - 2000.0) < 200.0
    # and the first step computes from them without a jump in the velocity estimate
    inst.fmu.doStep(0.0, H)
    assert inst.get("xi1", "xi2", "xi3") != [math.nan] * 3
    assert max(abs(v) for v in inst.get("xi1", "xi2", "xi3")) < 1e-3


@pytest.mark.parametrize("params, name", [
    ({"lambda1": 0.0}, "lambda1"), ({"q_dist1": -1.0}, "q_dist1"), ({"width3": -0.1}, "width3"),
    ({"p6": 0.0}, "p6"), ({"T_redundant": 3500.0}, "T_redundant"), ({"h_comm_max": 0.0}, "h_comm_max"),
    ({"iso_window_min": 0.5, "iso_window_max": 0.2}, "iso_window_max"), ({"detect_h": 0.0}, "detect_h"),
])
def test_invalid_parameters_fail_initialization_naming_them(inst: Instance, params: dict, name: str) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(**params)
    msg = expect_error(inst.log, inst.fmu.exitInitializationMode, contains=name)
    assert "invalid parameters" in msg
    inst.fmu.reset()
    inst.init()
    inst.fmu.doStep(0.0, H)


def test_out_of_range_integer_parameter_is_refused(inst: Instance) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    expect_error(inst.log, inst.set, redundant_thruster=5, contains="redundant_thruster")
    assert inst.get1("redundant_thruster") == 1


@pytest.mark.parametrize("name", ["x", "phi", "y_ref"])
def test_non_finite_input_is_refused_naming_it(inst: Instance, name: str) -> None:
    inst.init()
    expect_error(inst.log, inst.set, **{name: math.nan}, contains=name)
    inst.fmu.doStep(0.0, H)  # the instance goes on with the previous value


def test_step_beyond_h_comm_max_is_refused_and_the_instance_survives(inst: Instance) -> None:
    inst.init()
    inst.fmu.doStep(0.0, H)
    before = inst.get(*OUTS)
    expect_error(inst.log, inst.fmu.doStep, H, 0.05, contains="h_comm_max")
    assert inst.get(*OUTS) == before


def test_variable_communication_steps_up_to_h_comm_max(inst: Instance) -> None:
    inst.init()
    t = 0.0
    for h in (0.001, 0.01, 0.025, 0.004):
        inst.set(x=0.01, y=0.01)
        inst.fmu.doStep(t, h)
        t += h
    assert all(math.isfinite(v) for v in inst.get(*OUTS))


def test_fmu_state_and_serialization_replay_bit_for_bit(unzipped: Path) -> None:
    a = Instance(unzipped, name="a")
    b = Instance(unzipped, name="b")
    try:
        a.init()
        _drive(a, 0.0, 300)
        state = a.fmu.getFMUstate()
        blob = a.fmu.serializeFMUstate(state)
        ref = _drive(a, 3.0, 300, fault_at=4.0)           # through detection and isolation
        assert a.get1("fault_detected")
        a.fmu.setFMUstate(state)
        assert _drive(a, 3.0, 300, fault_at=4.0) == ref
        b.init()
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))  # another instance
        assert _drive(b, 3.0, 300, fault_at=4.0) == ref
        a.fmu.freeFMUstate(state)
    finally:
        a.free()
        b.free()


def test_reset_gives_a_fresh_instance(unzipped: Path) -> None:
    a = Instance(unzipped, name="a")
    try:
        a.init()
        first = _drive(a, 0.0, 500, fault_at=3.0)
        a.fmu.terminate()
        a.fmu.reset()
        a.init()
        assert _drive(a, 0.0, 500, fault_at=3.0) == first
    finally:
        a.free()


def test_instances_do_not_share_state(unzipped: Path) -> None:
    solo = Instance(unzipped, name="solo")
    p = Instance(unzipped, name="p")
    q = Instance(unzipped, name="q")
    try:
        solo.init()
        ref = _drive(solo, 0.0, 400, fault_at=3.0)
        p.init()
        q.init(lambda1=0.9, redundant_thruster=4)
        rows = []
        for k in range(400):  # interleaved with a differently parameterised instance
            t = k * H
            x, y, phi = _measurement(t, 3.0)
            for i in (p, q):
                i.set(x=x, y=y, phi=phi)
                i.fmu.doStep(t, H)
            rows.append(p.get(*OUTS))
        assert rows == ref
    finally:
        for i in (solo, p, q):
            i.free()


def test_alarm_and_isolation_are_logged_as_events(inst: Instance) -> None:
    """Closed loop with the independent Python plant (cosim/pyplant.py), T2 stuck at 2000 N at 3 s."""
    from cosim.pyplant import PythonPlant
    plant = PythonPlant()
    plant.setup(0.0, 10.0, {"fault_thruster": 2, "fault_type": 1, "fault_time": 3.0, "fault_value": 2000.0})
    plant.exit_initialization()
    inst.init()
    for k in range(500):
        t = k * H
        inst.set(x=plant.get_value("x_meas"), y=plant.get_value("y_meas"), phi=plant.get_value("phi_meas"))
        inst.fmu.doStep(t, H)
        for j, T in enumerate(inst.get("T1", "T2", "T3", "T4"), start=1):
            plant.set_value(f"T{j}", T)
        plant.do_step(t, H)
    assert inst.get("fault_detected", "fault_thruster") == [True, 2]
    assert 3.0 < inst.get1("t_detect") < 3.1 and inst.get1("t_isolate") < 3.3
    events = [r.message for r in inst.log.records if r.category == "logEvents"]
    assert any("alarm at t = " in m for m in events), inst.log.text()
    assert any("isolated at t = " in m and "confidence" in m for m in events), inst.log.text()
    assert not inst.log.errors()
