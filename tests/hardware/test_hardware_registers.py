"""Register map of the Robotiq 3F: the manual's example, bit positions, round trips, errors."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gripstate.hardware.robotiq_registers import (
    COMMAND_FIELDS,
    FINGERS,
    STATUS_FIELDS,
    ActivationStatus,
    FaultSeverity,
    FingerCommand,
    FingerStatus,
    GraspMode,
    GripperCommand,
    GripperStatus,
    MotionStatus,
    ObjectStatus,
    RegisterError,
    decode_command,
    decode_positions,
    decode_status,
    encode_command,
    encode_status,
    fault_description,
    fault_severity,
    registers_to_bytes,
)


def test_manual_example_status_byte_0xF9():
    # Manual: gripper status byte 0xF9 = activated, gIMC 3 (done), gSTA 3 (at request).
    status = decode_status([0xF9 << 8, 0, 0, 0, 0, 0, 0, 0])
    assert status.activated
    assert status.activation == ActivationStatus.DONE
    assert status.motion == MotionStatus.AT_REQUEST
    assert status.go  # bit 3
    assert status.mode == GraspMode.BASIC
    assert status.ready


def test_status_byte_is_the_high_byte_of_register_0():
    # 0xF9 in the low byte of register 0 is the OBJECT STATUS byte, not the gripper status.
    status = decode_status([0x00F9, 0, 0, 0, 0, 0, 0, 0])
    assert not status.activated and status.activation == ActivationStatus.RESET
    assert status.fingers["A"].object == ObjectStatus.CONTACT_OPENING  # bits 0-1 = 1
    assert status.fingers["B"].object == ObjectStatus.CONTACT_CLOSING  # bits 2-3 = 2
    assert status.fingers["C"].object == ObjectStatus.AT_REQUEST  # bits 4-5 = 3
    assert status.fingers["S"].object == ObjectStatus.AT_REQUEST  # bits 6-7 = 3


@pytest.mark.parametrize(
    ("values", "byte", "expected"),
    [
        ({"activate": True}, 0, 0x01),
        ({"mode": GraspMode.SCISSOR, "activate": False}, 0, 0x06),
        ({"go": True, "activate": False}, 0, 0x08),
        ({"auto_release": True, "activate": False}, 0, 0x10),
        ({"individual_fingers": True, "activate": False}, 1, 0x04),
        ({"individual_scissor": True, "activate": False}, 1, 0x08),
    ],
)
def test_command_bits_land_where_the_manual_says(values, byte, expected):
    data = registers_to_bytes(encode_command(GripperCommand(**values)))
    assert data[byte] == expected
    assert sum(data) == expected  # nothing else set


def test_finger_bytes_order_and_high_byte_first():
    cmd = GripperCommand(
        individual_fingers=True,
        fingers={
            "A": FingerCommand(1, 2, 3),
            "B": FingerCommand(4, 5, 6),
            "C": FingerCommand(7, 8, 9),
            "S": FingerCommand(10, 11, 12),
        },
    )
    regs = encode_command(cmd)
    assert len(regs) == 8
    data = registers_to_bytes(regs)
    assert list(data[3:15]) == list(range(1, 13))  # rPRA rSPA rFRA rPRB ... rFRS
    assert data[2] == 0 and data[15] == 0  # reserved
    assert regs[1] == (0 << 8) | 1  # register 1 = (reserved, rPRA)
    assert regs[2] == (2 << 8) | 3  # register 2 = (rSPA, rFRA)


def test_close_all_at_full_speed_and_force():
    # The usual "close" command: rACT + rGTO = 0x09, then rPRA rSPA rFRA = 0xFF.
    cmd = GripperCommand(go=True, fingers={"A": FingerCommand(255, 255, 255)})
    assert encode_command(cmd)[:3] == [0x0900, 0x00FF, 0xFFFF]


def test_fields_do_not_overlap():
    for fields in (COMMAND_FIELDS, STATUS_FIELDS):
        used = set()
        for f in fields:
            bits = {(f.byte, f.shift + i) for i in range(f.width)}
            assert not bits & used, f.name
            used |= bits


finger_cmd = st.builds(FingerCommand, st.integers(0, 255), st.integers(0, 255), st.integers(0, 255))


@settings(max_examples=60, deadline=None)
@given(
    activate=st.booleans(),
    mode=st.sampled_from(list(GraspMode)),
    go=st.booleans(),
    release=st.booleans(),
    icf=st.booleans(),
    ics=st.booleans(),
    fingers=st.fixed_dictionaries({n: finger_cmd for n in FINGERS}),
)
def test_command_round_trip(activate, mode, go, release, icf, ics, fingers):
    cmd = GripperCommand(activate, mode, go, release, icf, ics, fingers)
    regs = encode_command(cmd)
    assert all(0 <= r <= 0xFFFF for r in regs)
    assert decode_command(regs) == cmd


finger_status = st.builds(
    FingerStatus,
    st.integers(0, 255),
    st.integers(0, 255),
    st.integers(0, 255),
    st.sampled_from(list(ObjectStatus)),
)


@settings(max_examples=60, deadline=None)
@given(
    activated=st.booleans(),
    mode=st.sampled_from(list(GraspMode)),
    go=st.booleans(),
    imc=st.sampled_from(list(ActivationStatus)),
    sta=st.sampled_from(list(MotionStatus)),
    fault=st.integers(0, 255),
    fingers=st.fixed_dictionaries({n: finger_status for n in FINGERS}),
)
def test_status_round_trip(activated, mode, go, imc, sta, fault, fingers):
    status = GripperStatus(activated, mode, go, imc, sta, fault, fingers)
    assert decode_status(encode_status(status)) == status


def test_individual_control_off_means_finger_a_commands_all():
    cmd = GripperCommand(fingers={"A": FingerCommand(200, 10, 20), "B": FingerCommand(5, 5, 5)})
    assert cmd.finger("B") == cmd.finger("C") == FingerCommand(200, 10, 20)
    on = GripperCommand(individual_fingers=True, fingers=cmd.fingers)
    assert on.finger("B") == FingerCommand(5, 5, 5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"position": 256}, r"position.*0\.\.255.*256"),
        ({"position": -1}, r"position.*0\.\.255.*-1"),
        ({"speed": 1.5}, r"speed.*integer.*1\.5"),
        ({"force": "10"}, r"force.*integer"),
    ],
)
def test_finger_command_validation(kwargs, match):
    with pytest.raises(RegisterError, match=match):
        FingerCommand(**kwargs)


def test_bad_blocks_and_names():
    with pytest.raises(RegisterError, match="expected 8 registers, got 7"):
        decode_status([0] * 7)
    with pytest.raises(RegisterError, match=r"status registers\[3\].*0\.\.65535.*70000"):
        decode_status([0, 0, 0, 70000, 0, 0, 0, 0])
    with pytest.raises(RegisterError, match="unknown names"):
        GripperCommand(fingers={"D": FingerCommand()})
    with pytest.raises(RegisterError, match="mode"):
        GripperCommand(mode=7)


def test_fault_codes():
    assert fault_severity(0x00) == FaultSeverity.NONE
    assert fault_severity(0x05) == FaultSeverity.PRIORITY
    assert fault_severity(0x09) == FaultSeverity.MINOR
    assert fault_severity(0x0F) == FaultSeverity.MAJOR
    assert "activation" in fault_description(0x0D) and "major" in fault_description(0x0D)
    assert "reset" in fault_description(0x0F)
    assert "unknown" in fault_description(0x0C)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 0xFFFF), min_size=8, max_size=8))
def test_the_live_loops_light_decode_agrees_with_the_full_one(registers):
    # decode_positions (gPO and gMOD only, the live tick's read) against decode_status
    status = decode_status(registers)
    for names in (("A", "B", "C"), ("C", "A"), ("S",)):
        pos, mode = decode_positions(registers, names)
        assert pos == status.positions(names) and mode is status.mode


def test_the_light_decode_checks_what_the_full_one_checks():
    with pytest.raises(RegisterError, match="expected 8 registers"):
        decode_positions([0] * 7)
    with pytest.raises(RegisterError, match="0..65535"):
        decode_positions([0] * 7 + [70000])
    with pytest.raises(RegisterError, match="expected some of"):
        decode_positions([0] * 8, ("A", "D"))
    # numpy integers and bools still pass through the checked path
    import numpy as np

    regs = [np.uint16(0xF9 << 8), *([True] + [0] * 6)]
    assert decode_positions(regs)[0] == decode_status(regs).positions()
