"""FMU states of build/ROVController.fmu that are consistent on the outside (header, checksum,
variable ranges all fine) but hold an impossible controller block are refused before use.

The controller indexes its thruster arrays with fields of that block (the isolated thruster once
reconfigured, the redundant thruster, the history ring index) and sub-steps the observer
h / h_obs_max times, so a block from a file with fault_thruster = 0 while reconfigured, or with
h_obs_max = 1e-300, would make fmi2DoStep write outside the instance or never return.  Without the
model's check_state hook, fmi2DeSerializeFMUstate accepted such blocks.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest

from fmi_support import Instance, expect_error, extract, fmu_path
from test_controller_defaults import _DOUBLES

MODEL = "ROVController"
H = 0.01

# Layout of the controller block (controller_fmu.c ctrl_model = rov_ctrl, then zp[3], zd[3], vp[3]):
# rov_ctrl starts with rov_ctrl_params (the doubles of test_controller_defaults._DOUBLES, T_redundant
# the last, then the ints redundant_thruster, fdi_enabled, reconfig_enabled, reserved) and ends
# with 8 ints.
PAR_H_OBS_MAX = _DOUBLES.index("h_obs_max") * 8
PAR_T_REDUNDANT = _DOUBLES.index("T_redundant") * 8
PAR_REDUNDANT_THRUSTER = len(_DOUBLES) * 8
INTS_FROM_END = 72 + 8 * 4
INT_NAMES = ("started", "armed", "fault_detected", "fault_thruster", "n_iso", "reconfigured", "n_alarms",
             "n_unexplained")


def _fnv1a(data: bytes, h: int = 14695981039346656037) -> int:
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return extract(fmu_path(MODEL), tmp_path_factory.mktemp("ctrl_state") / "fmu")


@pytest.fixture
def inst(unzipped: Path):
    i = Instance(unzipped, name="controller")
    i.init()
    i.set(x=0.2, y=-0.1, phi=0.05)
    for k in range(20):
        i.fmu.doStep(k * H, H)
    yield i
    i.free()


class StateBytes:
    """A serialized state with the controller block's fields addressable, re-checksummed on output."""

    def __init__(self, data: bytes) -> None:
        self.b = bytearray(data)
        self.vars_off, self.vars_size, self.model_off, self.model_size = struct.unpack_from("<QQQQ", self.b, 24)
        self.ints_off = self.model_off + self.model_size - INTS_FROM_END

    def get_int(self, name: str) -> int:
        return struct.unpack_from("<i", self.b, self.ints_off + 4 * INT_NAMES.index(name))[0]

    def set_int(self, name: str, value: int) -> None:
        struct.pack_into("<i", self.b, self.ints_off + 4 * INT_NAMES.index(name), value)

    def get_par(self, offset: int, fmt: str) -> float | int:
        return struct.unpack_from(fmt, self.b, self.model_off + offset)[0]

    def set_par(self, offset: int, fmt: str, value: float | int) -> None:
        struct.pack_into(fmt, self.b, self.model_off + offset, value)

    def data(self) -> bytes:
        v = bytes(self.b[self.vars_off:self.vars_off + self.vars_size])
        m = bytes(self.b[self.model_off:self.model_off + self.model_size])
        struct.pack_into("<Q", self.b, 56, _fnv1a(m, _fnv1a(v)))
        return bytes(self.b)


def _serialized(inst: Instance) -> StateBytes:
    state = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    s = StateBytes(data)
    # the layout this test assumes, checked on the real block
    assert struct.unpack_from("<9d", s.b, s.model_off + s.model_size - 72) == pytest.approx(
        (0.2, -0.1, 0.05, 1.0, 1.0, math.radians(30.0), 0.0, 0.0, 0.0))
    assert s.get_int("started") == 1 and s.get_int("fault_thruster") == 0 and s.get_int("n_alarms") == 0
    assert s.get_par(PAR_T_REDUNDANT, "<d") == 500.0 and s.get_par(PAR_REDUNDANT_THRUSTER, "<i") == 1
    assert s.get_par(PAR_H_OBS_MAX, "<d") == 1e-3
    return s


def test_an_untouched_re_checksummed_block_is_restored(inst: Instance) -> None:
    s = _serialized(inst)
    restored = inst.fmu.deSerializeFMUstate(s.data())
    inst.fmu.setFMUstate(restored)
    inst.fmu.freeFMUstate(restored)
    inst.fmu.doStep(20 * H, H)


@pytest.mark.parametrize("field,value", [
    ("reconfigured", 1),          # reconfigured with fault_thruster 0: command indexes T[-1]
    ("fault_thruster", 9),        # isolated thruster 9 of 4
    ("n_alarms", -1),             # negative counts
    ("n_unexplained", -3),
    ("armed", 2),
])
def test_impossible_controller_bookkeeping_is_refused(inst: Instance, field: str, value: int) -> None:
    s = _serialized(inst)
    if field == "fault_thruster":
        s.set_int("fault_detected", 1)
    s.set_int(field, value)
    expect_error(inst.log, inst.fmu.deSerializeFMUstate, s.data(), contains="impossible model state")


@pytest.mark.parametrize("offset,fmt,value,name", [
    (PAR_REDUNDANT_THRUSTER, "<i", 0, "redundant_thruster"),   # T[-1] before any fault
    (PAR_H_OBS_MAX, "<d", 1e-300, "h_obs_max"),               # 2.5e297 observer sub-steps per step
])
def test_impossible_controller_parameters_in_the_block_are_refused(inst: Instance, offset: int, fmt: str,
                                                                   value: float | int, name: str) -> None:
    s = _serialized(inst)
    s.set_par(offset, fmt, value)
    text = expect_error(inst.log, inst.fmu.deSerializeFMUstate, s.data(), contains="impossible model state")
    assert name in text


def test_h_obs_max_needing_too_many_sub_steps_is_refused_at_initialization(unzipped: Path) -> None:
    i = Instance(unzipped, name="tiny_h_obs")
    try:
        i.fmu.setupExperiment(startTime=0.0)
        i.fmu.enterInitializationMode()
        i.set(h_obs_max=1e-300)
        text = expect_error(i.log, i.fmu.exitInitializationMode, contains="h_obs_max")
        assert "sub-steps" in text
    finally:
        i.free()
