"""The FMU-state header of the shared FMI layer (fmus/common/fmu_layer.c), through both FMUs:
the stored state-machine state must be one legal state, checked without undefined behaviour, and a
state past initialization must carry a built model block.

Header layout 2 (snap_header): fsm_state is the int32 at byte 196, initialized the one at 200.
The checksum covers the variables and the model block only, so these fields are patched as is.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from fmi_support import Instance, expect_error, extract, fmu_path

FSM_STATE, INITIALIZED = 196, 200
ST_INSTANTIATED, ST_STEP_COMPLETE, ST_TERMINATED = 1 << 0, 1 << 4, 1 << 6


@pytest.fixture(scope="module", params=["ROVPlant", "ROVController"])
def unzipped(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path(request.param), tmp_path_factory.mktemp(request.param) / "fmu")


def _state_bytes(inst: Instance) -> bytes:
    state = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    return data


def _patched(data: bytes, offset: int, value: int) -> bytes:
    b = bytearray(data)
    struct.pack_into("<i", b, offset, value)
    return bytes(b)


def test_the_header_fields_are_where_this_test_patches_them(unzipped: Path) -> None:
    inst = Instance(unzipped)
    try:
        inst.init()
        inst.fmu.doStep(0.0, 0.01)
        data = _state_bytes(inst)
        assert struct.unpack_from("<ii", data, FSM_STATE) == (ST_STEP_COMPLETE, 1)
    finally:
        inst.free()


@pytest.mark.parametrize("fsm_state", [-2**31, -1, 0, 3, 1 << 2, 1 << 8, 1 << 30])
def test_an_impossible_state_machine_state_is_refused(unzipped: Path, fsm_state: int) -> None:
    """INT32_MIN is hardening finding H4: the single-bit test st & (st - 1) overflowed (UBSan
    reports it in the --sanitize build); 1 << 2 is Model Exchange's EventMode in a CS state."""
    inst = Instance(unzipped)
    try:
        inst.init()
        inst.fmu.doStep(0.0, 0.01)
        data = _patched(_state_bytes(inst), FSM_STATE, fsm_state)
        expect_error(inst.log, inst.fmu.deSerializeFMUstate, data, contains="impossible values")
    finally:
        inst.free()


@pytest.mark.parametrize("fsm_state", [ST_STEP_COMPLETE, ST_TERMINATED])
def test_a_state_past_initialization_without_a_built_model_is_refused(unzipped: Path, fsm_state: int) -> None:
    """initialized = 0 skips the model's check_state (an unbuilt block is all zeros): a stepping
    state claiming it would run the model on an unchecked block."""
    inst = Instance(unzipped)
    try:
        inst.init()
        inst.fmu.doStep(0.0, 0.01)
        data = _patched(_patched(_state_bytes(inst), FSM_STATE, fsm_state), INITIALIZED, 0)
        expect_error(inst.log, inst.fmu.deSerializeFMUstate, data, contains="impossible values")
    finally:
        inst.free()


def test_an_instantiated_state_without_a_built_model_is_still_restored(unzipped: Path) -> None:
    inst = Instance(unzipped)
    try:
        data = _state_bytes(inst)  # taken right after instantiation: nothing built yet
        assert struct.unpack_from("<ii", data, FSM_STATE) == (ST_INSTANTIATED, 0)
        inst.init()
        restored = inst.fmu.deSerializeFMUstate(data)
        inst.fmu.setFMUstate(restored)
        inst.fmu.freeFMUstate(restored)
        inst.init()  # back in Instantiated: the normal life cycle works again
        inst.fmu.doStep(0.0, 0.01)
    finally:
        inst.free()
