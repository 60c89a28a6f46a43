"""Seed programs for hardening/fuzz_fmu.c (its input grammar: an opcode byte, bit 7 = instance
slot, low 5 bits = operation, then that operation's argument bytes).  A few typical importer
sessions give the fuzzer a head start; it mutates from there.

    python hardening/make_seeds.py DIR
"""
from __future__ import annotations

import struct
import sys
from pathlib import Path

INIT, STEPS, GET_STATE, SERIALIZE, DESERIALIZE, TERMINATE, RESET = 30, 18, 19, 22, 23, 5, 6
REPLAY, RESET_CHECK, FREE, INSTANTIATE, SET_STATE, STEP, DEBUG_LOG, ME = 28, 29, 1, 0, 20, 16, 24, 27


def word_mutation(offset: int, value: int) -> bytes:
    """deserialize mutation 'replace the aligned int at offset by value' (rd_int case 5: raw)."""
    return bytes([1]) + struct.pack("<I", offset) + bytes([5]) + struct.pack("<i", value)


SEEDS: dict[str, bytes] = {
    "session": bytes([1, INIT, STEPS, 63, STEPS, 63, TERMINATE]),
    "state_roundtrip": bytes([1, INIT, STEPS, 20, GET_STATE, 0, SERIALIZE, 0, DESERIALIZE, 0x81, 0,
                              STEPS, 20, REPLAY, 4]),
    "reset": bytes([1, INIT, STEPS, 30, RESET_CHECK, 0, STEPS, 30]),
    "two_instances": bytes([1, INIT, 0x80 | INSTANTIATE, 0, 4, 0, 0, 0x80 | INIT, STEPS, 10,
                            0x80 | STEPS, 10, GET_STATE, 1, 0x80 | SET_STATE, 0x82, FREE]),
    "logging": bytes([1, DEBUG_LOG, 0x05, 1, INIT, STEPS, 3, DEBUG_LOG, 0x00, STEPS, 3]),
    # a Model Exchange session: every ME op with bit 7 uses the declared sizes and reads one
    # value byte per state first (0 -> 0.0); low bits pick the call
    "model_exchange": bytes([1, INSTANTIATE, 0, 4, 3, 0, INIT])
    + bytes([ME, 0x88]) + bytes(6)                    # fmi2EnterContinuousTimeMode
    + bytes([ME, 0x81]) + bytes(6)                    # fmi2SetContinuousStates(0...)
    + bytes([ME, 0x82]) + bytes(6)                    # fmi2GetDerivatives
    + bytes([ME, 0x89]) + bytes(6) + bytes([1])       # fmi2CompletedIntegratorStep
    + bytes([ME, 0x80]) + bytes(6) + bytes([11, 5])   # fmi2SetTime(5.0)
    + bytes([ME, 0x86]) + bytes(6)                    # fmi2EnterEventMode
    + bytes([ME, 0x87]) + bytes(6),                   # fmi2NewDiscreteStates
}


# Reproducers of fixed findings (hardening-findings.md), kept as seeds so that they stay fixed.
SEEDS.update({
    "H2_state_offset": bytes([1, INIT, STEPS, 5, GET_STATE, 0, SERIALIZE, 0, DESERIALIZE, 0x81, 1])
    + word_mutation(24, 1 << 30) + bytes([STEPS, 3]),
    "H1_huge_step": bytes([1, INIT, STEP, 6, 255, 9, 0]),  # t exact; rd_step 255 -> rd_real case 9: 1e300
})


SEEDS.update({
    # H4: fsm_state (byte 196 of the layout-2 header) = INT32_MIN -> signed overflow in valid_fsm_state
    "H4_fsm_state_int_min": bytes([1, INIT, STEPS, 5, GET_STATE, 0, SERIALIZE, 0, DESERIALIZE, 0x81, 1])
    + word_mutation(196, -2**31) + bytes([STEPS, 3]),
})


def main(argv: list[str]) -> int:
    out = Path(argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, data in SEEDS.items():
        (out / f"seed-{name}").write_bytes(data)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
