"""FMU state of ROVPlant.fmu: get/set and serialize/deserialize continue bit-identically (also in
another process), fmi2Reset restores start values and time, instances do not interact."""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest

from fmi_support import (Instance, expect_error, extract, fmu_path, replay_in_another_process, run_in_two_threads,
                         same_bits, solo_run)

MODEL = "ROVPlant"
H = 0.01
OUT = ["x", "y", "phi", "x_dot", "y_dot", "phi_dot", "T1_actual", "T2_actual", "T3_actual", "T4_actual"]
# incipient fault (eq. 12) of T3 inside a step: the FMU state must carry the latch and T_pre
PARAMS = dict(fault_thruster=3, fault_type=2, fault_time=0.505, fault_value=-1500.0, fault_tau=0.3,
              p1=3300.0, p6=900.0, Vcx=0.15, Vcy=-0.05)
SNAP_STEP, END_STEP = 30, 120


def command(k: int) -> list[float]:
    """A thrust sequence that changes every step, so a wrong restore cannot go unnoticed."""
    return [800.0 + 400.0 * np.sin(0.1 * k), -300.0 + 50.0 * k % 700, 1200.0 * np.cos(0.07 * k), 950.0]


def run(inst: Instance, k0: int, k1: int) -> np.ndarray:
    vr_in = [inst.vr(n) for n in ("T1", "T2", "T3", "T4")]
    vr_out = [inst.vr(n) for n in OUT]
    rows = []
    for k in range(k0, k1):
        inst.fmu.setReal(vr_in, command(k))
        inst.fmu.doStep(k * H, H)
        rows.append(inst.fmu.getReal(vr_out))
    return np.array(rows)


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path(MODEL), tmp_path_factory.mktemp("state") / "fmu")


@pytest.fixture
def inst(unzipped: Path):
    i = Instance(unzipped, name="a", logging_on=False)
    i.init(**PARAMS)
    yield i
    i.free()


@pytest.fixture(scope="module")
def reference(unzipped: Path) -> np.ndarray:
    """Outputs of steps SNAP_STEP..END_STEP of one uninterrupted run."""
    return solo_run(unzipped, lambda i: run(i, 0, END_STEP), **PARAMS)[SNAP_STEP:]


def test_get_set_state_continues_bit_identically(inst: Instance, reference: np.ndarray) -> None:
    run(inst, 0, SNAP_STEP)
    state = inst.fmu.getFMUstate()
    first = run(inst, SNAP_STEP, END_STEP)
    assert same_bits(first, reference)
    assert inst.get1("fault_active")
    inst.fmu.setFMUstate(state)                        # back to t = 0.3: time and latch restored
    assert not inst.get1("fault_active")
    again = run(inst, SNAP_STEP, END_STEP)
    assert same_bits(again, reference)
    inst.fmu.setFMUstate(state)                        # a state can be set more than once
    assert same_bits(run(inst, SNAP_STEP, END_STEP), reference)
    inst.fmu.freeFMUstate(state)
    assert state.value is None


def test_state_is_a_deep_copy_usable_by_another_instance(unzipped: Path, inst: Instance,
                                                         reference: np.ndarray) -> None:
    run(inst, 0, SNAP_STEP)
    state = inst.fmu.getFMUstate()
    run(inst, SNAP_STEP, END_STEP)                     # the source instance moves on
    other = Instance(unzipped, name="b", logging_on=False)
    try:
        other.init()                                   # default parameters: all replaced by the state
        other.fmu.setFMUstate(state)
        assert same_bits(run(other, SNAP_STEP, END_STEP), reference)
        assert other.get1("p1") == PARAMS["p1"]
    finally:
        inst.fmu.freeFMUstate(state)
        other.free()


def test_serialized_state_continues_bit_identically(inst: Instance, reference: np.ndarray) -> None:
    run(inst, 0, SNAP_STEP)
    state = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    assert data[:8] == b"FMU2SNAP"
    run(inst, SNAP_STEP, END_STEP)
    restored = inst.fmu.deSerializeFMUstate(data)
    inst.fmu.setFMUstate(restored)
    inst.fmu.freeFMUstate(restored)                    # the instance does not depend on the state object
    assert same_bits(run(inst, SNAP_STEP, END_STEP), reference)


def test_serialized_state_restores_in_another_process(inst: Instance, unzipped: Path, tmp_path: Path,
                                                      reference: np.ndarray) -> None:
    run(inst, 0, SNAP_STEP)
    state = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    assert same_bits(replay_in_another_process(unzipped, data, tmp_path, "test_fmi_state:run", SNAP_STEP, END_STEP),
                     reference)


def test_foreign_or_damaged_state_bytes_are_refused(unzipped: Path, inst: Instance) -> None:
    run(inst, 0, 5)
    state = inst.fmu.getFMUstate()
    good = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    damaged = {
        "bad magic": b"X" + good[1:],
        "truncated": good[:-8],
        "too short": good[:16],
        "other GUID": good.replace(inst.md.guid.encode()[:10], b"{ffffffff-"),
    }
    for what, data in damaged.items():
        assert data != good, what
        expect_error(inst.log, inst.fmu.deSerializeFMUstate, data)
    me = Instance(unzipped, kind="me", name="me", logging_on=False)
    try:
        me.fmu.setupExperiment(startTime=0.0)
        me.fmu.enterInitializationMode()
        expect_error(me.log, me.fmu.deSerializeFMUstate, good, contains="other fmuType")
    finally:
        me.free()
    before = inst.get(*OUT)
    inst.fmu.doStep(5 * H, H)                           # the instance was not touched
    assert inst.get(*OUT) != before


def test_set_state_recovers_from_the_error_state(unzipped: Path, reference: np.ndarray) -> None:
    a = Instance(unzipped, name="a", logging_on=False)
    b = Instance(unzipped, name="b", logging_on=False)
    try:
        a.init(**PARAMS)
        run(a, 0, SNAP_STEP)
        state = a.fmu.getFMUstate()
        data = a.fmu.serializeFMUstate(state)
        a.fmu.freeFMUstate(state)
        b.fmu.setupExperiment(startTime=0.0)
        b.fmu.enterInitializationMode()
        b.set(T_max=-1.0)
        expect_error(b.log, b.fmu.exitInitializationMode, contains="T_max")
        expect_error(b.log, b.fmu.doStep, 0.0, H, contains="illegal call sequence")  # Error state
        s = b.fmu.deSerializeFMUstate(data)
        b.fmu.setFMUstate(s)
        b.fmu.freeFMUstate(s)
        assert same_bits(run(b, SNAP_STEP, END_STEP), reference)
    finally:
        a.free()
        b.free()


def test_reset_restores_start_values_and_time(unzipped: Path, inst: Instance) -> None:
    want = solo_run(unzipped, lambda i: run(i, 0, 50))
    run(inst, 0, 80)                                    # perturbed parameters, fault, t = 0.8
    inst.fmu.reset()
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    for v in inst.md.modelVariables:                    # every start value is back
        if v.start is not None:
            got = inst.get1(v.name)
            assert str(got).lower() == str(v.start).lower() or got == type(got)(float(v.start)), v.name
    inst.fmu.exitInitializationMode()
    assert inst.get(*OUT) == [0.0] * len(OUT)
    assert inst.fmu.getRealStatus(2) == 0.0             # fmi2LastSuccessfulTime: time is back to 0
    assert same_bits(run(inst, 0, 50), want)


def test_two_instances_in_one_process_do_not_interact(unzipped: Path) -> None:
    other = dict(fault_thruster=1, fault_type=1, fault_time=0.2, fault_value=0.0, x0=1.0, phi0=0.3)
    want_a, want_b = (solo_run(unzipped, lambda i: run(i, 0, 60), **p) for p in (PARAMS, other))
    a = Instance(unzipped, name="a", logging_on=False)
    b = Instance(unzipped, name="b", logging_on=False)
    try:
        a.init(**PARAMS)
        b.init(**other)
        rows_a, rows_b = [], []
        for k in range(60):                             # interleaved, every step
            rows_a.append(run(a, k, k + 1)[0])
            rows_b.append(run(b, k, k + 1)[0])
        assert same_bits(np.array(rows_a), want_a)
        assert same_bits(np.array(rows_b), want_b)
    finally:
        a.free()
        b.free()


def test_model_exchange_state_round_trip(unzipped: Path) -> None:
    me = Instance(unzipped, kind="me", name="me", logging_on=False)
    try:
        f = me.fmu
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        me.set(**PARAMS)
        f.exitInitializationMode()
        info = f.newDiscreteStates()
        assert info[4] and info[5] == PARAMS["fault_time"]   # the fault time is announced as a time event
        f.enterContinuousTimeMode()
        f.setReal([me.vr("T1")], [1000.0])

        def vec(getter) -> list[float]:
            buf = (ctypes.c_double * 6)()
            getter(buf, 6)
            return list(buf)

        state = f.getFMUstate()
        dx0 = vec(f.getDerivatives)
        x = (ctypes.c_double * 6)(0.4, -0.2, 0.1, 0.3, 0.0, -0.05)
        f.setContinuousStates(x, 6)
        f.setTime(0.25)
        assert vec(f.getDerivatives) != dx0
        assert vec(f.getContinuousStates) == list(x)
        f.setFMUstate(state)
        assert vec(f.getDerivatives) == dx0
        assert vec(f.getContinuousStates) == [0.0] * 6
        f.freeFMUstate(state)
    finally:
        me.free()


def test_get_state_into_an_existing_state_overwrites_it(inst: Instance, reference: np.ndarray) -> None:
    """FMI 2.0: if *FMUstate is not NULL on entry it is a previous state, to be reused."""
    state = inst.fmu.getFMUstate()                     # at t = 0
    run(inst, 0, SNAP_STEP)
    address = state.value
    inst.fmu.fmi2GetFMUstate(inst.fmu.component, ctypes.byref(state))
    assert state.value == address                      # same object, new content
    run(inst, SNAP_STEP, END_STEP)
    inst.fmu.setFMUstate(state)
    assert same_bits(run(inst, SNAP_STEP, END_STEP), reference)
    inst.fmu.freeFMUstate(state)


def test_instances_stepped_from_two_threads_at_once_equal_solo_runs(unzipped: Path, reference: np.ndarray) -> None:
    for got in run_in_two_threads(unzipped, lambda i: i.init(**PARAMS), lambda i: run(i, 0, END_STEP)[SNAP_STEP:]):
        assert same_bits(got, reference)


def test_tampered_state_bytes_are_refused_before_use(inst: Instance) -> None:
    """Hardening finding H2: a deserialized state with a corrupted offset made fmi2SetFMUstate read
    out of bounds.  Every header field, the checksum and the model block are checked first."""
    import struct
    run(inst, 0, 5)
    state = inst.fmu.getFMUstate()
    good = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)

    def patched(offset: int, fmt: str, value) -> bytes:
        b = bytearray(good)
        struct.pack_into(fmt, b, offset, value)
        return bytes(b)

    cases = {
        "vars_offset": patched(24, "<Q", 1 << 40),
        "model_offset": patched(40, "<Q", 1 << 40),
        "payload bit flip": good[:-20] + bytes([good[-20] ^ 1]) + good[-19:],
        "padding grown": good + b"\0" * 16,  # size is fine, but must not change anything: accepted below
    }
    for what, data in cases.items():
        if what == "padding grown":
            s = inst.fmu.deSerializeFMUstate(data)     # extra trailing bytes are ignored, not read as state
            inst.fmu.freeFMUstate(s)
            continue
        expect_error(inst.log, inst.fmu.deSerializeFMUstate, data)
    before = inst.get(*OUT)
    inst.fmu.doStep(5 * H, H)
    assert inst.get(*OUT) != before                  # the instance was never touched


def _fnv1a(data: bytes, h: int = 14695981039346656037) -> int:
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def test_a_consistent_but_impossible_model_state_is_refused(inst: Instance) -> None:
    """Even with a correct checksum, a plant block with a NaN state is not restored (check_state)."""
    import struct
    run(inst, 0, 5)
    x = inst.get1("x")
    state = inst.fmu.getFMUstate()
    b = bytearray(inst.fmu.serializeFMUstate(state))
    inst.fmu.freeFMUstate(state)
    vars_off, vars_size, model_off, model_size = struct.unpack_from("<QQQQ", b, 24)
    model = bytes(b[model_off:model_off + model_size])
    pos = model.find(struct.pack("<d", x))                 # z[0] inside the rov_plant block
    assert pos >= 0
    struct.pack_into("<d", b, model_off + pos, math.nan)
    checksum = _fnv1a(bytes(b[model_off:model_off + model_size]), _fnv1a(bytes(b[vars_off:vars_off + vars_size])))
    struct.pack_into("<Q", b, 56, checksum)
    expect_error(inst.log, inst.fmu.deSerializeFMUstate, bytes(b), contains="impossible model state")
