"""ROVPlant.fmu under bad input and misuse: every case gets fmi2Error (or NULL from fmi2Instantiate)
and a logged reason, never a crash; a refused call leaves the instance usable."""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CoSimulation, fmi2ModelExchange

from fmi_support import (DECLARED_CATEGORIES, FMI_ERROR, Instance, LogCapture, expect_error, expect_raw_error,
                         extract, fmu_path)

MODEL = "ROVPlant"
H = 0.01


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path(MODEL), tmp_path_factory.mktemp("misuse") / "fmu")


@pytest.fixture
def inst(unzipped: Path):
    i = Instance(unzipped, name="plant")
    yield i
    i.free()


@pytest.fixture
def running(inst: Instance) -> Instance:
    inst.init()
    return inst


def _raw_slave(unzipped: Path) -> FMU2Slave:
    """A loaded library without an instance, to call fmi2Instantiate with arbitrary arguments."""
    from fmpy import read_model_description
    md = read_model_description(str(unzipped))
    return FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier=MODEL, instanceName="raw")


def _instantiate(fmu: FMU2Slave, log: LogCapture | None, name: bytes | None, kind: int, guid: bytes | None,
                 uri: bytes | None = b"file:///tmp/resources", logging_on: bool = True) -> int | None:
    cb = ctypes.byref(log.callbacks) if log is not None else None
    return fmu.fmi2Instantiate(name, kind, guid, uri, cb, 0, 1 if logging_on else 0)


# ---- fmi2Instantiate ----------------------------------------------------------------------------

@pytest.mark.parametrize("name, guid_ok, kind, expect", [
    (b"p", False, fmi2CoSimulation, "GUID"),
    (None, True, fmi2CoSimulation, "instanceName"),
    (b"", True, fmi2CoSimulation, "instanceName"),
    (b"p", True, 7, "fmuType 7"),
])
def test_instantiate_refuses_bad_arguments_with_a_message(unzipped: Path, name, guid_ok, kind, expect) -> None:
    fmu = _raw_slave(unzipped)
    log = LogCapture()
    try:
        guid = fmu.guid.encode() if guid_ok else b"{00000000-0000-0000-0000-000000000000}"
        assert _instantiate(fmu, log, name, kind, guid) is None
        assert any(expect in m for m in log.errors()), log.text()
        assert _instantiate(fmu, log, b"p", fmi2CoSimulation, None) is None  # NULL GUID too
    finally:
        fmu.freeLibrary()


def test_instantiate_without_usable_callbacks_returns_null(unzipped: Path) -> None:
    fmu = _raw_slave(unzipped)
    try:
        assert _instantiate(fmu, None, b"p", fmi2CoSimulation, fmu.guid.encode()) is None
        log = LogCapture()
        log.callbacks.allocateMemory = ctypes.cast(None, type(log.callbacks.allocateMemory))
        assert _instantiate(fmu, log, b"p", fmi2CoSimulation, fmu.guid.encode()) is None
        assert any("allocateMemory" in m for m in log.errors()), log.text()
    finally:
        fmu.freeLibrary()


@pytest.mark.parametrize("uri, path", [
    (b"file:///tmp/a%20b/resources", "/tmp/a b/resources"),
    (b"file:///tmp/a%20b/resources/", "/tmp/a b/resources/"),
    (b"file:/tmp/a%20b/resources", "/tmp/a b/resources"),
    (b"file://localhost/tmp/a%20b/resources", "/tmp/a b/resources"),
    (b"FILE://LocalHost/tmp/a%20b/resources", "/tmp/a b/resources"),
    (b"file:////tmp/a%20b/resources", "/tmp/a b/resources"),
    (b"file:///tmp/100%25/res", "/tmp/100%/res"),           # decoded once: %25 -> %, not further
    (b"file:///tmp/x%2541/res", "/tmp/x%41/res"),
])
def test_resource_uri_forms_give_the_local_path(unzipped: Path, uri: bytes, path: str) -> None:
    fmu = _raw_slave(unzipped)
    log = LogCapture()
    try:
        c = _instantiate(fmu, log, b"p", fmi2CoSimulation, fmu.guid.encode(), uri)
        assert c is not None, log.text()
        msgs = [r.message for r in log.records if r.category == "logEvents"]
        assert f"fmi2Instantiate: resources at '{path}'" in msgs, log.text()
        fmu.fmi2FreeInstance(c)
    finally:
        fmu.freeLibrary()


@pytest.mark.parametrize("uri", [b"http://example.com/res", b"file://remotehost/share/res", b"relative/dir"])
def test_unusable_resource_uri_is_a_warning_not_an_error(unzipped: Path, uri: bytes) -> None:
    fmu = _raw_slave(unzipped)
    log = LogCapture()
    try:
        c = _instantiate(fmu, log, b"p", fmi2CoSimulation, fmu.guid.encode(), uri)
        assert c is not None and not log.errors()
        assert any(r.category == "logStatusWarning" and "fmuResourceLocation" in r.message for r in log.records)
        fmu.fmi2FreeInstance(c)
    finally:
        fmu.freeLibrary()


def test_logger_gets_environment_instance_name_and_declared_categories_only(running: Instance) -> None:
    running.set(T1=100.0)
    for k in range(10):
        running.fmu.doStep(k * H, H)
    with pytest.raises(FMICallException) as e:         # not expect_error: it clears the log
        running.fmu.doStep(0.5, H)
    assert e.value.status == FMI_ERROR
    assert running.log.records
    assert {r.category for r in running.log.records} <= DECLARED_CATEGORIES
    assert {r.instance for r in running.log.records} == {"plant"}


def test_logging_off_still_reports_errors_only(unzipped: Path) -> None:
    inst = Instance(unzipped, logging_on=False)
    try:
        inst.init(fault_thruster=2, fault_type=1, fault_time=0.005)
        inst.fmu.doStep(0.0, H)
        assert inst.log.records == []
        expect_error(inst.log, inst.fmu.doStep, 1.0, H, contains="does not match")
        assert all(r.status >= FMI_ERROR for r in inst.log.records)
        # fmi2SetDebugLogging switches single categories on
        inst.fmu.setDebugLogging(True, ["logEvents"])
        inst.log.clear()
        inst.fmu.reset()
        inst.init(fault_thruster=2, fault_type=1, fault_time=0.005)
        inst.fmu.doStep(0.0, H)
        events = [r.message for r in inst.log.records if r.category == "logEvents"]
        assert any("fault of thruster 2" in m for m in events), inst.log.text()
        assert all(r.category == "logEvents" for r in inst.log.records)
        expect_error(inst.log, inst.fmu.setDebugLogging, True, ["logNoSuchThing"], contains="logNoSuchThing")
    finally:
        inst.free()


# ---- bad values -------------------------------------------------------------------------------

@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", ["T1", "T2", "T3", "T4"])
def test_non_finite_input_is_refused_naming_the_variable(running: Instance, name: str, value: float) -> None:
    running.set(**{name: 123.0})
    msg = expect_error(running.log, running.set, **{name: value})
    assert name in msg and "non-finite" in msg, msg
    assert running.get1(name) == 123.0          # refused values are not stored
    running.fmu.doStep(0.0, H)                  # and the instance goes on


def test_non_finite_parameter_is_refused_before_initialization(inst: Instance) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    expect_error(inst.log, inst.set, p3=math.nan, contains="p3")      # in Instantiated
    inst.fmu.enterInitializationMode()
    expect_error(inst.log, inst.set, p3=math.inf, contains="p3")      # in InitializationMode
    assert inst.get1("p3") == 1345.0


@pytest.mark.parametrize("params, names", [
    ({"p1": 0.0}, "p1"), ({"p1": -3000.0}, "p1"), ({"p6": 0.0}, "p6"), ({"p6": -1.0}, "p6"),
    ({"T_max": 0.0}, "T_max"), ({"T_max": -5.0}, "T_max"),
    ({"fault_type": 2, "fault_thruster": 1, "fault_tau": 0.0}, "fault_tau"),
    ({"fault_type": 2, "fault_thruster": 1, "fault_tau": -1.0}, "fault_tau"),
])
def test_invalid_parameters_fail_initialization_with_the_reason(inst: Instance, params: dict, names: str) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(**params)
    msg = expect_error(inst.log, inst.fmu.exitInitializationMode, contains=names)
    assert "invalid parameters" in msg
    # the instance is in Error: stepping is refused, reset recovers it
    expect_error(inst.log, inst.fmu.doStep, 0.0, H, contains="illegal call sequence")
    inst.fmu.reset()
    inst.init()
    inst.fmu.doStep(0.0, H)


@pytest.mark.parametrize("value", [-1, 5, 100])
def test_fault_thruster_outside_0_to_4_is_refused(inst: Instance, value: int) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    msg = expect_error(inst.log, inst.set, fault_thruster=value, contains="fault_thruster")
    assert "outside its declared range [0, 4]" in msg, msg
    assert inst.get1("fault_thruster") == 0
    inst.fmu.exitInitializationMode()


@pytest.mark.parametrize("h_max", [0.0, -1e-3, 1e-10, 4.9e-324])
def test_h_max_below_1e_9_is_refused(inst: Instance, h_max: float) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    expect_error(inst.log, inst.set, h_max=h_max, contains="h_max")


@pytest.mark.parametrize("h, h_max", [(1e300, 1e-3), (1e5, 1e-3), (0.1, 1e-9)])
def test_a_step_needing_more_than_1e7_sub_steps_is_refused_not_hung(inst: Instance, h: float, h_max: float) -> None:
    """Hardening finding H1: a garbage step size used to hang the importer."""
    inst.init(h_max=h_max)
    msg = expect_error(inst.log, inst.fmu.doStep, 0.0, h, contains="sub-steps")
    assert "h_max" in msg
    inst.fmu.reset()
    inst.init()
    inst.fmu.doStep(0.0, 100.0)     # 1e5 sub-steps: a long step is still fine


# ---- stepping -----------------------------------------------------------------------------------

@pytest.mark.parametrize("h", [0.0, -0.01, math.nan, math.inf])
def test_non_positive_or_non_finite_step_is_refused(running: Instance, h: float) -> None:
    expect_error(running.log, running.fmu.doStep, 0.0, h, contains="communicationStepSize")
    running.fmu.doStep(0.0, H)  # still usable


def test_communication_point_jitter_is_accepted_but_a_gap_is_not(running: Instance) -> None:
    t = 0.0
    for _ in range(3):
        running.fmu.doStep(t, 0.1)
        t += 0.1
    assert t == 0.30000000000000004
    running.fmu.doStep(0.3, 0.1)                     # the exact value is fine too
    t_fmu = 0.4
    for bad in (0.41, 0.3, 0.0, t_fmu * (1 + 1e-7)):
        msg = expect_error(running.log, running.fmu.doStep, bad, 0.1, contains="does not match the FMU time")
        assert repr(bad) in msg or f"{bad:.17g}" in msg
    running.fmu.doStep(t_fmu * (1 + 1e-12), 0.1)   # tiny relative jitter


def test_stop_time_is_enforced_only_when_defined(inst: Instance) -> None:
    inst.init(stop_time=0.02)
    inst.fmu.doStep(0.0, H)
    inst.fmu.doStep(H, H)
    expect_error(inst.log, inst.fmu.doStep, 2 * H, H, contains="stopTime")
    inst.fmu.reset()
    inst.fmu.fmi2SetupExperiment(inst.fmu.component, 0, 0.0, 0.0, 0, math.nan)  # libcosim#267
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(0.0, 1.0)


def test_setup_experiment_checks_its_arguments(inst: Instance) -> None:
    f = inst.fmu
    for bad_tol in (math.nan, 0.0, -1.0):          # ignored with a warning: nothing depends on it
        inst.log.clear()
        assert f.fmi2SetupExperiment(f.component, 1, bad_tol, 0.0, 0, 0.0) == 0
        assert any(r.category == "logStatusWarning" and "tolerance" in r.message for r in inst.log.records)
    expect_error(inst.log, f.fmi2SetupExperiment, f.component, 0, 0.0, math.nan, 0, 0.0, contains="startTime")
    expect_error(inst.log, f.fmi2SetupExperiment, f.component, 0, 0.0, 5.0, 1, 1.0, contains="stopTime")
    f.setupExperiment(tolerance=1e-6, startTime=5.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    expect_error(inst.log, f.doStep, 0.0, H, contains="does not match")
    f.doStep(5.0, H)
    assert f.getRealStatus(2) == pytest.approx(5.0 + H, abs=0)  # fmi2LastSuccessfulTime


# ---- call sequence and permissions ------------------------------------------------------------

def test_calls_in_the_wrong_state_are_illegal_call_sequences(inst: Instance) -> None:
    f, log = inst.fmu, inst.log
    seq = "illegal call sequence"
    expect_error(log, f.doStep, 0.0, H, contains=seq)                     # before initialization
    expect_error(log, f.getReal, [inst.vr("x")], contains=seq)            # no values before init mode
    expect_error(log, f.exitInitializationMode, contains=seq)
    expect_error(log, f.terminate, contains=seq)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    expect_error(log, f.enterInitializationMode, contains=seq)            # a second time
    expect_error(log, f.setupExperiment, None, 0.0, None, contains=seq)
    expect_error(log, f.doStep, 0.0, H, contains=seq)
    f.exitInitializationMode()
    expect_error(log, f.exitInitializationMode, contains=seq)
    expect_raw_error(log, f, "fmi2SetTime", ctypes.c_void_p(f.component), ctypes.c_double(0.0),
                     contains="not available for a Co-Simulation")
    f.doStep(0.0, H)
    f.terminate()
    expect_error(log, f.terminate, contains=seq)                          # a second terminate
    expect_error(log, f.doStep, H, H, contains=seq)
    expect_error(log, f.setReal, [inst.vr("T1")], [1.0], contains=seq)
    assert f.getReal([inst.vr("x")])[0] == pytest.approx(inst.get1("x"))  # results stay readable
    f.reset()
    inst.init()
    f.doStep(0.0, H)


def test_free_without_terminate_and_after_error(unzipped: Path) -> None:
    a = Instance(unzipped, name="a")
    a.init()
    a.fmu.doStep(0.0, H)
    a.free()                                   # no terminate
    b = Instance(unzipped, name="b")
    b.fmu.setupExperiment(startTime=0.0)
    b.fmu.enterInitializationMode()
    b.set(p1=-1.0)
    expect_error(b.log, b.fmu.exitInitializationMode, contains="p1")
    b.free()                                   # in the Error state


def test_outputs_and_fixed_parameters_cannot_be_set(running: Instance) -> None:
    expect_error(running.log, running.fmu.setReal, [running.vr("x")], [1.0], contains="x is an output")
    expect_error(running.log, running.fmu.setReal, [running.vr("der(x)")], [1.0], contains="calculated")
    expect_error(running.log, running.fmu.setReal, [running.vr("p1")], [2000.0], contains="fixed parameter")
    expect_error(running.log, running.fmu.setInteger, [running.vr("fault_type")], [1], contains="fixed parameter")
    expect_error(running.log, running.fmu.setBoolean, [running.vr("fault_active")], [True], contains="output")
    assert running.get1("p1") == 3000.0


def test_tunable_current_changes_between_steps(running: Instance) -> None:
    running.fmu.doStep(0.0, H)
    a0 = running.get1("der(x_dot)")
    running.set(Vcx=0.5)
    assert running.get1("der(x_dot)") > a0      # a stronger current pushes at once
    expect_error(running.log, running.fmu.setReal, [running.vr("Vcx")], [math.nan], contains="Vcx")
    assert running.get1("Vcx") == 0.5
    running.fmu.doStep(H, H)


def test_bad_arrays_value_references_and_types(running: Instance) -> None:
    f, log = running.fmu, running.log
    vr_x = running.vr("x")
    expect_error(log, f.fmi2GetReal, f.component, None, 1, None, contains="must not be NULL")
    expect_error(log, f.fmi2SetReal, f.component, None, 2, None, contains="must not be NULL")
    expect_error(log, f.getReal, [99999], contains="unknown value reference 99999")
    expect_error(log, f.setReal, [99999], [0.0], contains="unknown value reference 99999")
    expect_error(log, f.getInteger, [vr_x], contains="x (vr")
    expect_error(log, f.getBoolean, [vr_x], contains="not Boolean")
    # a call with one bad element changes nothing, not even the good elements before it
    expect_error(log, f.setReal, [running.vr("T1"), 99999], [42.0, 0.0])
    assert running.get1("T1") == 0.0
    assert f.fmi2GetReal(f.component, None, 0, None) == 0  # nvr = 0 with NULL arrays is fine


def test_functions_not_offered_say_so(running: Instance) -> None:
    f, log = running.fmu, running.log
    expect_error(log, f.getDirectionalDerivative, [running.vr("x")], [running.vr("T1")], [1.0],
                 contains="not provided")
    expect_error(log, f.fmi2CancelStep, f.component, contains="fmi2CancelStep")
    vr = (ctypes.c_uint * 1)(running.vr("T1"))
    expect_error(log, f.fmi2SetRealInputDerivatives, f.component, vr, 1, (ctypes.c_int * 1)(1),
                 (ctypes.c_double * 1)(0.0), contains="canInterpolateInputs")
    expect_error(log, f.fmi2GetRealOutputDerivatives, f.component, vr, 1, (ctypes.c_int * 1)(1),
                 (ctypes.c_double * 1)(), contains="maxOutputDerivativeOrder")
    s = (ctypes.c_char_p * 1)(b"x")
    expect_error(log, f.fmi2SetString, f.component, vr, 1, s, contains="is a Real variable, not String")
    with pytest.raises(FMICallException) as e:
        f.getIntegerStatus(0)
    assert e.value.status == 2  # fmi2Discard, as the standard allows


def test_model_exchange_misuse(unzipped: Path) -> None:
    me = Instance(unzipped, kind="me", name="me")
    try:
        f, log = me.fmu, me.log
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        expect_raw_error(log, f, "fmi2DoStep", ctypes.c_void_p(f.component), ctypes.c_double(0.0),
                         ctypes.c_double(H), ctypes.c_int(1), contains="not available for a Model Exchange")
        x = (ctypes.c_double * 6)()
        expect_error(log, f.fmi2SetContinuousStates, f.component, x, 6, contains="illegal call sequence")
        f.enterContinuousTimeMode()
        expect_error(log, f.fmi2SetContinuousStates, f.component, x, 5, contains="nx = 5")
        x[3] = math.nan
        expect_error(log, f.fmi2SetContinuousStates, f.component, x, 6, contains="non-finite")
        expect_error(log, f.fmi2SetTime, f.component, math.inf, contains="not finite")
        expect_error(log, f.fmi2GetDerivatives, f.component, None, 6, contains="must not be NULL")
        expect_error(log, f.setInteger, [me.vr("fault_type")], [1], contains="illegal call sequence")
        expect_error(log, f.setReal, [me.vr("Vcx")], [0.2], contains="event mode")
        f.setReal([me.vr("T1")], [100.0])  # continuous inputs are fine in continuous-time mode
    finally:
        me.free()


def test_a_step_that_would_go_non_finite_is_refused_and_keeps_the_last_state(inst: Instance) -> None:
    # p1, p6 > 0 pass the check, but 1e-300 kg makes eq. (1) overflow within the first step
    inst.init(p1=1e-300, p6=1e-300)
    inst.set(T1=3000.0, T2=3000.0, T3=3000.0, T4=-3000.0)
    msg = expect_error(inst.log, inst.fmu.doStep, 0.0, H, contains="non-finite state")
    assert "t = 0" in msg
    assert inst.get("x", "y", "phi", "x_dot", "y_dot", "phi_dot") == [0.0] * 6   # last good values
    expect_error(inst.log, inst.fmu.doStep, 0.0, H, contains="illegal call sequence")  # Error state
    inst.fmu.reset()
    inst.init()
    inst.fmu.doStep(0.0, H)


def test_percent_and_hash_in_messages_are_escaped_for_printf_style_loggers(unzipped: Path) -> None:
    """The logger treats the message as a format string: '%' and '#' arrive doubled."""
    fmu = _raw_slave(unzipped)
    raw: list[bytes] = []
    log = LogCapture()
    original = log._logger

    def keep_raw(env, instance, status, category, message):  # noqa: ANN001
        raw.append(message)
        original(env, instance, status, category, message)

    from fmpy.fmi2 import fmi2CallbackLoggerTYPE
    log._keep = fmi2CallbackLoggerTYPE(keep_raw)
    log.callbacks.logger = log._keep
    try:
        c = _instantiate(fmu, log, b"100% #1", fmi2CoSimulation, fmu.guid.encode(), b"file:///tmp/a%2525b")
        assert c is not None
        assert b"instance '100%% ##1'" in b"\n".join(raw)
        assert any("instance '100% #1'" in r.message for r in log.records)
        assert any("resources at '/tmp/a%25b'" in r.message for r in log.records)  # decoded once
        fmu.fmi2FreeInstance(c)
    finally:
        fmu.freeLibrary()
