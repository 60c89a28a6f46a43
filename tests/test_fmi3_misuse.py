"""The FMI 3.0 layer under misuse, like tests/test_fmi_misuse.py for FMI 2.0: every refused call
returns fmi3Error with a logged reason and changes nothing; a model failure moves the instance to
the Error state, from which fmi3Reset or fmi3SetFMUState recover.  Plus the FMU state API and the
Model Exchange time event of the plant's fault."""

from __future__ import annotations

import math
from ctypes import byref, c_bool, c_char_p, c_double, c_int32, c_size_t, c_uint32, c_uint8, c_void_p
from pathlib import Path

import numpy as np
import pytest

from fmi3_support import FMI3_ERROR, FMI3_OK, Inst, Library, extract3

MODELS = ("ROVPlant", "ROVController")
H = 0.01


@pytest.fixture(scope="module", params=MODELS)
def lib(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Library:
    return Library(extract3(request.param, tmp_path_factory.mktemp("fmi3") / request.param))


@pytest.fixture(scope="module")
def plant(tmp_path_factory: pytest.TempPathFactory) -> Library:
    return Library(extract3("ROVPlant", tmp_path_factory.mktemp("fmi3p") / "ROVPlant"))


@pytest.fixture
def inst(lib: Library):
    i = Inst(lib)
    yield i
    i.free()


def _first(lib: Library, causality: str, type_: str = "Float64") -> str:
    return next(v.name for v in lib.md.modelVariables if v.causality == causality and v.type == type_)


# ---- instantiation ------------------------------------------------------------------------------

@pytest.mark.parametrize("case, contains", [
    ("token", "instantiationToken"), ("empty name", "instanceName"), ("event mode", "eventModeUsed"),
])
def test_instantiation_refusals_return_null_with_a_message(lib: Library, case: str, contains: str) -> None:
    i = Inst(lib, name="" if case == "empty name" else "x", token="{bad}" if case == "token" else None,
             event_mode=case == "event mode")
    assert not i.h
    assert any(contains in m for m in i.log.errors()), i.log.text()


def test_model_exchange_only_where_the_xml_offers_it(lib: Library) -> None:
    i = Inst(lib, kind="me")
    try:
        assert bool(i.h) == (lib.md.modelExchange is not None), i.log.text()
        if not i.h:
            assert any("does not offer Model Exchange" in m for m in i.log.errors())
    finally:
        i.free()


def test_scheduled_execution_is_refused(lib: Library) -> None:
    i = Inst(lib)
    try:
        f = lib.dll.fmi3InstantiateScheduledExecution
        f.argtypes = [c_char_p, c_char_p, c_char_p, c_bool, c_bool, c_void_p, type(i.log.callback),
                      c_void_p, c_void_p, c_void_p]
        assert f(b"s", lib.token.encode(), None, False, True, None, i.log.callback, None, None, None) is None
        assert any("Scheduled" in m or "Model Exchange and/or Co-Simulation" in m for m in i.log.errors())
    finally:
        i.free()


def test_null_logger_is_allowed(lib: Library) -> None:
    h = lib.dll.fmi3InstantiateCoSimulation(b"quiet", lib.token.encode(), None, False, True, False, False, None, 0,
                                            None, type(Inst(lib).log.callback)(), None)
    assert h
    st = lib.call("fmi3DoStep", c_void_p(h), c_double(0.0), c_double(H), c_bool(True), None, None, None, None)
    assert st == FMI3_ERROR  # refused (illegal call sequence), and nobody to tell: no crash
    lib.dll.fmi3FreeInstance(c_void_p(h))


# ---- state machine ------------------------------------------------------------------------------

def test_calls_in_the_wrong_state_are_illegal_call_sequences(inst: Inst) -> None:
    inst.expect_error(inst.step(0.0, H), "illegal call sequence (instance is in state Instantiated)")
    inst.expect_error(inst("fmi3ExitInitializationMode"), "illegal call sequence")
    inst.expect_error(inst("fmi3Terminate"), "illegal call sequence")
    inst.init()
    inst.expect_error(inst("fmi3EnterInitializationMode", c_bool(False), c_double(0), c_double(0), c_bool(False),
                           c_double(0)), "illegal call sequence (instance is in state StepMode)")
    assert inst.step(0.0, H) == FMI3_OK
    assert inst("fmi3Terminate") == FMI3_OK
    inst.expect_error(inst.step(H, H), "state Terminated")
    inst.get(_first(inst.lib, "output"))  # final values stay readable
    assert inst("fmi3Reset") == FMI3_OK
    inst.init()
    assert inst.step(0.0, H) == FMI3_OK


def test_co_simulation_has_no_event_mode_and_no_me_functions(inst: Inst) -> None:
    inst.init()
    inst.expect_error(inst("fmi3EnterEventMode"), "hasEventMode")
    inst.expect_error(inst("fmi3EnterStepMode"), "hasEventMode")
    b = c_bool()
    d = c_double()
    inst.expect_error(inst("fmi3UpdateDiscreteStates", byref(b), byref(b), byref(b), byref(b), byref(b), byref(d)),
                      "not available for a Co-Simulation instance")
    inst.expect_error(inst("fmi3GetNumberOfContinuousStates", byref(c_size_t())), "not available for a Co-Simulation")
    assert inst.step(0.0, H) == FMI3_OK  # still usable


def test_functions_not_offered_say_so(inst: Inst) -> None:
    inst.init()
    inst.expect_error(inst("fmi3EnterConfigurationMode"), "no structural parameters")
    inst.expect_error(inst("fmi3GetDirectionalDerivative", None, c_size_t(0), None, c_size_t(0), None, c_size_t(0),
                           None, c_size_t(0)), "providesDirectionalDerivatives")
    inst.expect_error(inst("fmi3GetAdjointDerivative", None, c_size_t(0), None, c_size_t(0), None, c_size_t(0),
                           None, c_size_t(0)), "providesAdjointDerivatives")
    inst.expect_error(inst("fmi3GetIntervalDecimal", None, c_size_t(0), None, None), "no clocks")
    inst.expect_error(inst("fmi3ActivateModelPartition", c_uint32(1), c_double(0.0)), "Scheduled Execution")
    inst.expect_error(inst("fmi3GetNumberOfVariableDependencies", c_uint32(1), byref(c_size_t())),
                      "providesPerElementDependencies")
    assert inst("fmi3GetOutputDerivatives", None, c_size_t(0), None, None, c_size_t(0)) == FMI3_OK
    assert inst.step(0.0, H) == FMI3_OK


# ---- arguments ----------------------------------------------------------------------------------

@pytest.mark.parametrize("h", [0.0, -H, math.nan, math.inf])
def test_bad_step_sizes_are_refused_and_change_nothing(inst: Inst, h: float) -> None:
    inst.init()
    out = _first(inst.lib, "output")
    before = inst.get(out)
    inst.expect_error(inst.step(0.0, h), "communicationStepSize > 0")
    assert inst.get(out) == before
    assert inst.step(0.0, H) == FMI3_OK


def test_communication_point_jitter_is_accepted_but_a_gap_is_not(inst: Inst) -> None:
    inst.init()
    assert inst.step(0.0, H) == FMI3_OK
    assert inst.step(0.010000000000000002, H) == FMI3_OK
    inst.expect_error(inst.step(0.03 + H, H), "a skipped or repeated step?")
    assert inst.step(0.02, H) == FMI3_OK


def test_stop_time_is_enforced(inst: Inst) -> None:
    inst.init(stop=2 * H)
    assert inst.step(0.0, H) == FMI3_OK and inst.step(H, H) == FMI3_OK
    inst.expect_error(inst.step(2 * H, H), "beyond the stopTime")


def test_enter_initialization_checks_the_experiment(inst: Inst) -> None:
    inst.expect_error(inst("fmi3EnterInitializationMode", c_bool(False), c_double(0), c_double(math.nan),
                           c_bool(False), c_double(0)), "startTime")
    inst.expect_error(inst("fmi3EnterInitializationMode", c_bool(False), c_double(0), c_double(1.0), c_bool(True),
                           c_double(0.5)), "stopTime")
    inst.init()  # the refusals left it in Instantiated


def test_null_output_pointers_of_do_step_are_refused(inst: Inst) -> None:
    inst.init()
    inst.expect_error(inst("fmi3DoStep", c_double(0.0), c_double(H), c_bool(True), None, None, None, None),
                      "eventHandlingNeeded must not be NULL")
    assert inst.step(0.0, H) == FMI3_OK


def test_values_references_types_and_counts_are_checked(inst: Inst) -> None:
    inst.init()
    out = _first(inst.lib, "output")
    vrs = (c_uint32 * 1)(inst.vr(out))
    vals = (c_double * 2)()
    inst.expect_error(inst("fmi3GetFloat64", vrs, c_size_t(1), vals, c_size_t(2)), "nValues = 2")
    inst.expect_error(inst("fmi3GetFloat64", (c_uint32 * 1)(999999), c_size_t(1), vals, c_size_t(1)),
                      "unknown value reference 999999")
    inst.expect_error(inst("fmi3GetInt32", vrs, c_size_t(1), (c_int32 * 1)(), c_size_t(1)),
                      f"{out} (vr {inst.vr(out)}) is a Float64 variable, not Int32")
    inst.expect_error(inst("fmi3GetFloat32", vrs, c_size_t(1), (c_double * 1)(), c_size_t(1)),
                      "is a Float64 variable, not Float32")
    inst.expect_error(inst("fmi3GetUInt8", vrs, c_size_t(1), (c_uint8 * 1)(), c_size_t(1)), "not UInt8")
    inst.expect_error(inst("fmi3GetFloat64", None, c_size_t(1), vals, c_size_t(1)), "must not be NULL")
    assert inst("fmi3GetFloat32", None, c_size_t(0), None, c_size_t(0)) == FMI3_OK  # nothing asked


def test_outputs_time_and_fixed_parameters_cannot_be_set_and_refusals_change_nothing(inst: Inst) -> None:
    inst.init()
    out = _first(inst.lib, "output")
    before = inst.get(out)
    inst.expect_error(inst.set(out, 1.0), f"{out} is an output")
    assert inst.get(out) == before
    time_vr = next(v.valueReference for v in inst.lib.md.modelVariables if v.causality == "independent")
    inst.expect_error(inst("fmi3SetFloat64", (c_uint32 * 1)(time_vr), c_size_t(1), (c_double * 1)(5.0), c_size_t(1)),
                      "independent variable")
    fixed = [v for v in inst.lib.md.modelVariables if v.causality == "parameter" and v.variability == "fixed"]
    if fixed:
        inst.expect_error(inst.set(fixed[0].name, float(fixed[0].start)), "cannot be changed after initialization")


def test_time_is_readable_as_the_independent_variable(inst: Inst) -> None:
    inst.init(start=1.5)
    assert inst.get("time") == 1.5
    assert inst.step(1.5, H) == FMI3_OK
    assert inst.get("time") == 1.5 + H


def test_non_finite_inputs_are_refused_by_name(inst: Inst) -> None:
    inst.init()
    for v in inst.lib.md.modelVariables:
        if v.causality == "input" and v.type == "Float64":
            before = inst.get(v.name)
            inst.expect_error(inst.set(v.name, math.nan), v.name)
            assert inst.get(v.name) == before


def test_logging_off_still_reports_errors_and_unknown_categories_are_refused(lib: Library) -> None:
    i = Inst(lib, logging_on=False)
    try:
        i.init()
        assert i.log.records == []                       # nothing but errors when logging is off
        i.expect_error(i.step(0.0, -1.0), "communicationStepSize")
        cats = (c_char_p * 1)(b"noSuchCategory")
        i.expect_error(i("fmi3SetDebugLogging", c_bool(True), c_size_t(1), cats), "unknown log category")
        assert {c for _, c, _ in i.log.records} <= {"logStatusError"}
    finally:
        i.free()


def test_messages_are_passed_unescaped(lib: Library) -> None:
    """FMI 3.0 messages are not printf formats: no '%' or '#' doubling (the FMI 2.0 layer doubles)."""
    i = Inst(lib, name="a%b#c")
    try:
        assert any("instance 'a%b#c'" in m for _, _, m in i.log.records), i.log.text()
    finally:
        i.free()


# ---- model failures and recovery (plant) --------------------------------------------------------

@pytest.mark.parametrize("param, value", [("p1", 0.0), ("p6", -1.0), ("T_max", 0.0)])
def test_invalid_parameters_fail_initialization_and_reset_recovers(plant: Library, param: str, value: float) -> None:
    i = Inst(plant)
    try:
        assert i("fmi3EnterInitializationMode", c_bool(False), c_double(0), c_double(0), c_bool(False),
                 c_double(0)) == FMI3_OK
        assert i.set(param, value) == FMI3_OK
        msg = i.expect_error(i("fmi3ExitInitializationMode"), param)
        assert "invalid parameters" in msg
        i.expect_error(i.step(0.0, H), "state Error")
        assert i("fmi3Reset") == FMI3_OK
        i.init()
        assert i.step(0.0, H) == FMI3_OK
    finally:
        i.free()


def test_out_of_range_parameter_is_refused_and_changes_nothing(plant: Library) -> None:
    i = Inst(plant)
    try:
        assert i("fmi3EnterInitializationMode", c_bool(False), c_double(0), c_double(0), c_bool(False),
                 c_double(0)) == FMI3_OK
        before = i.get("fault_thruster")
        i.expect_error(i.set("fault_thruster", 7), "outside its declared range [0, 4]")
        assert i.get("fault_thruster") == before
    finally:
        i.free()


def test_a_step_that_would_go_non_finite_is_refused_and_keeps_the_last_state(plant: Library) -> None:
    i = Inst(plant)
    try:
        # p1, p6 > 0 pass the check, but 1e-300 kg makes eq. (1) overflow within the first step
        i.init(p1=1e-300, p6=1e-300, T1=3000.0, T2=3000.0, T3=3000.0, T4=-3000.0)
        msg = i.expect_error(i.step(0.0, H), "non-finite state")
        assert "t = 0" in msg
        assert [i.get(n) for n in ("x", "y", "phi")] == [0.0] * 3  # last good values
        i.expect_error(i.step(0.0, H), "state Error")
    finally:
        i.free()


# ---- FMU state ----------------------------------------------------------------------------------

def _outputs(i: Inst) -> list[float]:
    return [float(i.get(v.name)) for v in i.lib.md.modelVariables if v.causality == "output"]


def test_fmu_state_round_trip_and_serialization_continue_bit_identically(lib: Library) -> None:
    a, b = Inst(lib, name="a"), Inst(lib, name="b")
    try:
        for i in (a, b):
            i.init()
        for k in range(20):
            assert a.step(k * H, H) == FMI3_OK
        st = c_void_p()
        assert a("fmi3GetFMUState", byref(st)) == FMI3_OK
        size = c_size_t()
        assert a("fmi3SerializedFMUStateSize", st, byref(size)) == FMI3_OK
        buf = (c_uint8 * size.value)()
        assert a("fmi3SerializeFMUState", st, buf, size) == FMI3_OK
        ref = []
        for k in range(20, 40):
            assert a.step(k * H, H) == FMI3_OK
            ref.append(_outputs(a))
        # back in the same instance
        assert a("fmi3SetFMUState", st) == FMI3_OK
        again = []
        for k in range(20, 40):
            assert a.step(k * H, H) == FMI3_OK
            again.append(_outputs(a))
        # deserialized into another instance
        st_b = c_void_p()
        assert b("fmi3DeserializeFMUState", buf, size, byref(st_b)) == FMI3_OK
        assert b("fmi3SetFMUState", st_b) == FMI3_OK
        other = []
        for k in range(20, 40):
            assert b.step(k * H, H) == FMI3_OK
            other.append(_outputs(b))
        assert np.array_equal(ref, again) and np.array_equal(ref, other)
        # damaged bytes are refused with the reason, the instance unchanged
        buf[size.value // 2] ^= 0xFF  # inside the checksummed payload (the tail may be alignment padding)
        st_c = c_void_p()
        b.expect_error(b("fmi3DeserializeFMUState", buf, size, byref(st_c)), "checksum")
        b.expect_error(b("fmi3DeserializeFMUState", buf, c_size_t(10), byref(st_c)), "too short")
        for s, i in ((st, a), (st_b, b)):
            assert i("fmi3FreeFMUState", byref(s)) == FMI3_OK and not s.value
    finally:
        a.free()
        b.free()


def test_an_fmi2_state_is_refused_by_the_fmi3_layer(lib: Library, tmp_path: Path) -> None:
    """The generation is part of the snapshot: FMI 2.0 bytes are not an FMI 3.0 state."""
    from fmi_support import Instance, extract, fmu_path
    i2 = Instance(extract(fmu_path(lib.model), tmp_path / "fmi2"))
    i3 = Inst(lib)
    try:
        i2.init()
        state = i2.fmu.getFMUState()
        raw = bytes(i2.fmu.serializeFMUState(state))
        i3.init()
        buf = (c_uint8 * len(raw)).from_buffer_copy(raw)
        st = c_void_p()
        i3.expect_error(i3("fmi3DeserializeFMUState", buf, c_size_t(len(raw)), byref(st)), "bad magic")
        i2.fmu.freeFMUState(state)
    finally:
        i2.free()
        i3.free()


def test_set_fmu_state_recovers_from_error(plant: Library) -> None:
    i = Inst(plant)
    try:
        i.init(h_max=1e-9)
        st = c_void_p()
        assert i("fmi3GetFMUState", byref(st)) == FMI3_OK
        i.expect_error(i.step(0.0, 0.1), "sub-steps")       # 1e8 sub-steps: refused, instance in Error
        i.expect_error(i.step(0.0, H), "state Error")
        assert i("fmi3SetFMUState", st) == FMI3_OK
        assert i.step(0.0, 1e-6) == FMI3_OK
        assert i("fmi3FreeFMUState", byref(st)) == FMI3_OK
    finally:
        i.free()


# ---- Model Exchange (plant) ---------------------------------------------------------------------

def test_model_exchange_reports_the_fault_time_as_a_time_event(plant: Library) -> None:
    i = Inst(plant, kind="me")
    try:
        i.init(fault_thruster=2, fault_type=1, fault_time=3.0, fault_value=2000.0)
        n = c_size_t()
        assert i("fmi3GetNumberOfContinuousStates", byref(n)) == FMI3_OK
        assert n.value == len(plant.md.derivatives) > 0
        flags = [c_bool() for _ in range(5)]
        t_next = c_double()
        assert i("fmi3UpdateDiscreteStates", *[byref(f) for f in flags], byref(t_next)) == FMI3_OK
        assert flags[4].value and t_next.value == 3.0, i.log.text()  # nextEventTimeDefined, nextEventTime
        assert i("fmi3EnterContinuousTimeMode") == FMI3_OK
        x = (c_double * n.value)()
        dx = (c_double * n.value)()
        assert i("fmi3GetContinuousStates", x, n) == FMI3_OK
        assert i("fmi3GetContinuousStateDerivatives", dx, n) == FMI3_OK
        i.expect_error(i("fmi3GetContinuousStates", x, c_size_t(n.value + 1)), "the model has")
        bad = (c_double * n.value)(*([math.nan] * n.value))
        i.expect_error(i("fmi3SetContinuousStates", bad, n), "non-finite")
        assert i("fmi3SetTime", c_double(3.0)) == FMI3_OK
        assert i("fmi3EnterEventMode") == FMI3_OK
        assert i("fmi3UpdateDiscreteStates", *[byref(f) for f in flags], byref(t_next)) == FMI3_OK
        assert not flags[4].value  # latched: no further time event
        i.expect_error(i.step(0.0, H), "not available for a Model Exchange instance")
    finally:
        i.free()
