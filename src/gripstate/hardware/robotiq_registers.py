"""Register map of the Robotiq 3-Finger Adaptive Gripper, as cited data, and pure (de)coders.

Source of the facts: the Robotiq 3-Finger Adaptive Robot Gripper instruction manual (sections
"Control" / "Robot output registers" and "Robot input registers & status") and the
ROS-Industrial ``robotiq`` driver (``robotiq_3f_gripper_control``, message definitions
``Robotiq3FGripper_robot_output`` / ``_robot_input``, formerly ``SModel``), as gathered in
``shared/reference/robotiq-3f.md``, section "Communication".

The gripper exchanges two blocks of 16 bytes, each carried by 8 Modbus registers, high byte first
(register ``k`` holds bytes ``2k`` (high) and ``2k + 1`` (low)):

* the **command** (robot output): written with FC16 at address 0 over TCP (0x03E8 over RTU);
* the **status** (robot input): read with FC04 from input register 0 over TCP (FC03 at 0x07D0
  over RTU).

Fingers are named as in the manual: ``A`` (the thumb, opposite B and C), ``B``, ``C`` and ``S``
(the scissor axis that spreads B and C). With individual finger control off (``rICF = 0``) the
bytes of finger A command all three fingers.

Everything here is a pure function of its arguments (no I/O), so the Modbus client, the
simulated gripper and the tests share one definition.
"""

from __future__ import annotations

import operator
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

__all__ = [
    "N_REGISTERS",
    "N_BYTES",
    "FINGERS",
    "Field",
    "COMMAND_FIELDS",
    "STATUS_FIELDS",
    "FAULTS",
    "GraspMode",
    "ActivationStatus",
    "MotionStatus",
    "ObjectStatus",
    "FaultSeverity",
    "FingerCommand",
    "GripperCommand",
    "FingerStatus",
    "GripperStatus",
    "RegisterError",
    "fault_description",
    "fault_severity",
    "registers_to_bytes",
    "bytes_to_registers",
    "pack_fields",
    "unpack_fields",
    "encode_command",
    "decode_command",
    "encode_status",
    "decode_status",
    "decode_positions",
]

N_REGISTERS = 8  # registers per block (command or status)
N_BYTES = 2 * N_REGISTERS
FINGERS = ("A", "B", "C", "S")  # finger A, B, C and the scissor axis S
BYTE_MAX = 255


class RegisterError(ValueError):
    """A register block or a field value is not what the Robotiq register map allows."""


# ---- the map ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Field:
    """One field of a 16-byte block: ``width`` bits at ``shift`` inside byte ``byte``."""

    name: str
    byte: int
    shift: int = 0
    width: int = 8
    doc: str = ""

    @property
    def max_value(self) -> int:
        return (1 << self.width) - 1


def _finger_bytes(
    finger: str, first_byte: int, names: tuple[str, str, str], docs: tuple[str, ...]
) -> tuple[Field, ...]:
    """Three consecutive whole-byte fields of one finger, e.g. rPRA, rSPA, rFRA at bytes 3-5."""
    return tuple(
        Field(f"{name}{finger}", first_byte + i, doc=doc)
        for i, (name, doc) in enumerate(zip(names, docs, strict=True))
    )


_CMD_FINGER_DOCS = (
    "requested position, 0 = fully open .. 255 = fully closed",
    "speed, 0 = slowest .. 255 = fastest",
    "force, 0 = weakest .. 255 = strongest",
)
_STA_FINGER_DOCS = (
    "echo of the requested position",
    "actual position from the encoder, 0 = open .. 255 = closed",
    "instantaneous motor current, 0..255 (uncalibrated)",
)

#: Command bytes (robot output registers). Byte 0 ACTION REQUEST, byte 1 GRIPPER OPTIONS,
#: byte 2 reserved, bytes 3-5 finger A (or all fingers when rICF = 0), 6-8 finger B,
#: 9-11 finger C, 12-14 scissor, 15 reserved.
COMMAND_FIELDS: tuple[Field, ...] = (
    Field("rACT", 0, 0, 1, "activate: 0 = reset (clears faults), 1 = activate"),
    Field("rMOD", 0, 1, 2, "grasping mode: 0 basic, 1 pinch, 2 wide, 3 scissor"),
    Field("rGTO", 0, 3, 1, "go to the requested position: 0 = stop, 1 = go"),
    Field("rATR", 0, 4, 1, "automatic release (opens all fingers, emergency)"),
    Field("rICF", 1, 2, 1, "individual control of fingers A, B, C"),
    Field("rICS", 1, 3, 1, "individual control of the scissor axis"),
    *_finger_bytes("A", 3, ("rPR", "rSP", "rFR"), _CMD_FINGER_DOCS),
    *_finger_bytes("B", 6, ("rPR", "rSP", "rFR"), _CMD_FINGER_DOCS),
    *_finger_bytes("C", 9, ("rPR", "rSP", "rFR"), _CMD_FINGER_DOCS),
    *_finger_bytes("S", 12, ("rPR", "rSP", "rFR"), _CMD_FINGER_DOCS),
)

#: Status bytes (robot input registers). Byte 0 GRIPPER STATUS, byte 1 OBJECT STATUS, byte 2
#: FAULT STATUS, bytes 3-5 finger A, 6-8 finger B, 9-11 finger C, 12-14 scissor, 15 reserved.
STATUS_FIELDS: tuple[Field, ...] = (
    Field("gACT", 0, 0, 1, "echo of rACT: 0 = reset, 1 = activated"),
    Field("gMOD", 0, 1, 2, "echo of rMOD: the grasping mode"),
    Field("gGTO", 0, 3, 1, "echo of rGTO: 0 = stopped, 1 = going to the requested position"),
    Field("gIMC", 0, 4, 2, "0 reset, 1 activation in progress, 2 mode change, 3 done"),
    Field(
        "gSTA",
        0,
        6,
        2,
        "0 moving, 1 one or two fingers stopped early, 2 all stopped early, 3 all at request",
    ),
    Field(
        "gDTA", 1, 0, 2, "finger A: 0 moving, 1 contact opening, 2 contact closing, 3 at request"
    ),
    Field("gDTB", 1, 2, 2, "finger B, as gDTA"),
    Field("gDTC", 1, 4, 2, "finger C, as gDTA"),
    Field("gDTS", 1, 6, 2, "scissor, as gDTA"),
    Field("gFLT", 2, 0, 8, "fault code, see FAULTS"),
    *_finger_bytes("A", 3, ("gPR", "gPO", "gCU"), _STA_FINGER_DOCS),
    *_finger_bytes("B", 6, ("gPR", "gPO", "gCU"), _STA_FINGER_DOCS),
    *_finger_bytes("C", 9, ("gPR", "gPO", "gCU"), _STA_FINGER_DOCS),
    *_finger_bytes("S", 12, ("gPR", "gPO", "gCU"), _STA_FINGER_DOCS),
)
_STATUS_AT = {f.name: f for f in STATUS_FIELDS}  # name -> field, for single-field reads


class GraspMode(IntEnum):
    """rMOD / gMOD."""

    BASIC = 0
    PINCH = 1
    WIDE = 2
    SCISSOR = 3


_MODES = tuple(GraspMode)  # gMOD value -> mode (two bits: every value is a mode)


class ActivationStatus(IntEnum):
    """gIMC: where the gripper is in its activation / mode-change sequence."""

    RESET = 0  # in reset (or automatic release); see the fault code if rACT is set
    ACTIVATING = 1
    MODE_CHANGE = 2
    DONE = 3  # activation and mode change completed


class MotionStatus(IntEnum):
    """gSTA: motion of the fingers as a whole (meaningful while gGTO = 1)."""

    MOVING = 0
    SOME_STOPPED = 1  # one or two fingers stopped before the requested position
    ALL_STOPPED = 2  # all fingers stopped before the requested position
    AT_REQUEST = 3  # all fingers reached the requested position


class ObjectStatus(IntEnum):
    """gDTA .. gDTS: one finger's motion / object detection."""

    MOVING = 0
    CONTACT_OPENING = 1  # stopped by a contact while opening
    CONTACT_CLOSING = 2  # stopped by a contact while closing
    AT_REQUEST = 3


class FaultSeverity(IntEnum):
    NONE = 0
    PRIORITY = 1  # the action is delayed; nothing is wrong with the hardware
    MINOR = 2  # fault LED continuous red
    MAJOR = 3  # a reset (rACT 0 -> 1) is needed


#: gFLT codes (manual, "Fault status"; ROS-Industrial robot_input message) -> (severity, meaning)
FAULTS: dict[int, tuple[FaultSeverity, str]] = {
    0x00: (FaultSeverity.NONE, "no fault"),
    0x05: (
        FaultSeverity.PRIORITY,
        "action delayed: the activation (or reactivation) must finish before this action",
    ),
    0x06: (FaultSeverity.PRIORITY, "action delayed: the mode change must finish first"),
    0x07: (FaultSeverity.PRIORITY, "the activation bit (rACT) must be set before any action"),
    0x09: (FaultSeverity.MINOR, "the communication chip is not ready (it may still be booting)"),
    0x0A: (
        FaultSeverity.MINOR,
        "mode change fault: interference detected on the scissor axis (for less than 20 s)",
    ),
    0x0B: (FaultSeverity.MINOR, "automatic release in progress"),
    0x0D: (
        FaultSeverity.MAJOR,
        "activation fault: check that nothing obstructs the fingers and no other error occurred",
    ),
    0x0E: (
        FaultSeverity.MAJOR,
        "mode change fault: interference detected on the scissor axis (for more than 20 s)",
    ),
    0x0F: (
        FaultSeverity.MAJOR,
        "automatic release completed: a reset and a new activation are required",
    ),
}


def fault_severity(code: int) -> FaultSeverity:
    """Severity of a gFLT code; unknown codes count by range (0x05-0x07 priority, ...)."""
    if code in FAULTS:
        return FAULTS[code][0]
    if 0x05 <= code <= 0x08:
        return FaultSeverity.PRIORITY
    if 0x09 <= code <= 0x0C:
        return FaultSeverity.MINOR
    return FaultSeverity.MAJOR


def fault_description(code: int) -> str:
    """Human text for a gFLT code, e.g. ``"0x0D (major): activation fault: ..."``."""
    sev = fault_severity(code)
    meaning = FAULTS[code][1] if code in FAULTS else "unknown fault code (not in the manual)"
    return f"0x{code:02X} ({sev.name.lower()}): {meaning}"


# ---- bytes <-> registers <-> fields ---------------------------------------------------------


def _as_int(value: Any, what: str, lo: int, hi: int) -> int:
    if isinstance(value, bool):
        value = int(value)
    try:
        v = operator.index(value)
    except TypeError:
        raise RegisterError(
            f"{what}: expected an integer in {lo}..{hi}, got {value!r} ({type(value).__name__})"
        ) from None
    if not lo <= v <= hi:
        raise RegisterError(f"{what}: expected an integer in {lo}..{hi}, got {v}")
    return v


_PACK_REGISTERS = struct.Struct(f">{N_REGISTERS}H")  # 8 big-endian 16-bit registers


def registers_to_bytes(registers: list[int], what: str = "registers") -> bytes:
    """8 registers (16-bit each) -> 16 bytes, high byte of each register first."""
    regs = list(registers)
    if len(regs) == N_REGISTERS and all(type(r) is int and 0 <= r <= 0xFFFF for r in regs):
        return _PACK_REGISTERS.pack(*regs)  # the live loop's case: one call, no checks left
    if len(regs) != N_REGISTERS:
        raise RegisterError(f"{what}: expected {N_REGISTERS} registers, got {len(regs)}")
    out = bytearray()
    for k, r in enumerate(regs):
        v = _as_int(r, f"{what}[{k}]", 0, 0xFFFF)
        out += bytes((v >> 8, v & 0xFF))
    return bytes(out)


def bytes_to_registers(data: bytes) -> list[int]:
    """16 bytes -> 8 registers, high byte first."""
    if len(data) != N_BYTES:
        raise RegisterError(f"expected {N_BYTES} bytes, got {len(data)}")
    return list(_PACK_REGISTERS.unpack(data))


_Layout = tuple[frozenset[str], tuple[tuple[str, int, int, int], ...]]
_LAYOUTS: dict[tuple[Field, ...], _Layout] = {}


def _layout(fields: tuple[Field, ...]) -> _Layout:
    """The field names and ``(name, byte, shift, max value)`` of a map, computed once."""
    out = _LAYOUTS.get(fields)
    if out is None:
        out = _LAYOUTS[fields] = (
            frozenset(f.name for f in fields),
            tuple((f.name, f.byte, f.shift, f.max_value) for f in fields),
        )
    return out


def pack_fields(values: dict[str, int], fields: tuple[Field, ...]) -> bytes:
    """Field values (missing = 0) -> 16 bytes. Unknown names and out-of-range values raise."""
    names, layout = _layout(fields)
    if not names.issuperset(values):
        unknown = sorted(set(values) - names)
        raise RegisterError(f"unknown register fields {unknown}; expected some of {sorted(names)}")
    out = bytearray(N_BYTES)
    for name, byte, shift, top in layout:
        v = values.get(name, 0)
        if type(v) is not int or not 0 <= v <= top:  # bools, numpy integers, errors
            v = _as_int(v, name, 0, top)
        out[byte] |= v << shift
    return bytes(out)


def unpack_fields(data: bytes, fields: tuple[Field, ...]) -> dict[str, int]:
    """16 bytes -> {field name: value}."""
    if len(data) != N_BYTES:
        raise RegisterError(f"expected {N_BYTES} bytes, got {len(data)}")
    return {name: (data[byte] >> shift) & top for name, byte, shift, top in _layout(fields)[1]}


# ---- typed command ------------------------------------------------------------------------


@dataclass(frozen=True)
class FingerCommand:
    """Requested position, speed and force of one finger (or all), each 0..255."""

    position: int = 0
    speed: int = BYTE_MAX
    force: int = 0

    def __post_init__(self) -> None:
        for name in ("position", "speed", "force"):
            object.__setattr__(
                self, name, _as_int(getattr(self, name), f"finger {name}", 0, BYTE_MAX)
            )


@dataclass(frozen=True)
class GripperCommand:
    """One full command (the 16 robot-output bytes).

    Attributes:
        activate: rACT (False = reset, which also clears major faults).
        mode: rMOD grasping mode.
        go: rGTO (True = move toward the requested positions; False = stop).
        auto_release: rATR (emergency release: all fingers open; needs a reset afterwards).
        individual_fingers: rICF (False = ``fingers["A"]`` commands A, B and C).
        individual_scissor: rICS.
        fingers: commands of ``"A"``, ``"B"``, ``"C"`` and ``"S"`` (missing ones = zeros).
    """

    activate: bool = True
    mode: GraspMode = GraspMode.BASIC
    go: bool = False
    auto_release: bool = False
    individual_fingers: bool = False
    individual_scissor: bool = False
    fingers: dict[str, FingerCommand] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "mode", GraspMode(self.mode))
        except ValueError:
            raise RegisterError(
                f"mode: expected one of {[m.name.lower() for m in GraspMode]} (0..3), "
                f"got {self.mode!r}"
            ) from None
        unknown = sorted(set(self.fingers) - set(FINGERS))
        if unknown:
            raise RegisterError(f"fingers: unknown names {unknown}; expected some of {FINGERS}")
        for name, cmd in self.fingers.items():
            if not isinstance(cmd, FingerCommand):
                raise RegisterError(f"fingers[{name!r}]: expected a FingerCommand, got {cmd!r}")
        full = {n: self.fingers.get(n, FingerCommand(0, 0, 0)) for n in FINGERS}
        object.__setattr__(self, "fingers", full)

    def finger(self, name: str) -> FingerCommand:
        """The command that applies to finger ``name`` (A's when individual control is off)."""
        if name not in FINGERS:
            raise RegisterError(f"unknown finger {name!r}; expected one of {FINGERS}")
        if name in ("B", "C") and not self.individual_fingers:
            return self.fingers["A"]
        return self.fingers[name]


def encode_command(cmd: GripperCommand) -> list[int]:
    """The 8 registers (high byte first) that carry ``cmd``."""
    values = {
        "rACT": int(cmd.activate),
        "rMOD": int(cmd.mode),
        "rGTO": int(cmd.go),
        "rATR": int(cmd.auto_release),
        "rICF": int(cmd.individual_fingers),
        "rICS": int(cmd.individual_scissor),
    }
    for n, f in cmd.fingers.items():
        values.update({f"rPR{n}": f.position, f"rSP{n}": f.speed, f"rFR{n}": f.force})
    return bytes_to_registers(pack_fields(values, COMMAND_FIELDS))


def decode_command(registers: list[int]) -> GripperCommand:
    """Inverse of :func:`encode_command` (reserved bits are ignored)."""
    v = unpack_fields(registers_to_bytes(registers, "command registers"), COMMAND_FIELDS)
    return GripperCommand(
        activate=bool(v["rACT"]),
        mode=GraspMode(v["rMOD"]),
        go=bool(v["rGTO"]),
        auto_release=bool(v["rATR"]),
        individual_fingers=bool(v["rICF"]),
        individual_scissor=bool(v["rICS"]),
        fingers={n: FingerCommand(v[f"rPR{n}"], v[f"rSP{n}"], v[f"rFR{n}"]) for n in FINGERS},
    )


# ---- typed status -------------------------------------------------------------------------


@dataclass(frozen=True)
class FingerStatus:
    """One finger's status bytes: echo of the request, encoder position, current, object."""

    requested: int
    position: int
    current: int
    object: ObjectStatus = ObjectStatus.MOVING

    def __post_init__(self) -> None:
        for name in ("requested", "position", "current"):
            v = getattr(self, name)
            if type(v) is not int or not 0 <= v <= BYTE_MAX:  # a plain byte needs no check
                object.__setattr__(self, name, _as_int(v, name, 0, BYTE_MAX))
        if type(self.object) is not ObjectStatus:
            object.__setattr__(self, "object", ObjectStatus(self.object))


@dataclass(frozen=True)
class GripperStatus:
    """The 16 robot-input bytes, typed.

    Attributes:
        activated: gACT.
        mode: gMOD.
        go: gGTO.
        activation: gIMC.
        motion: gSTA.
        fault: gFLT code (0 = none), see :func:`fault_description`.
        fingers: ``"A"``, ``"B"``, ``"C"``, ``"S"`` -> :class:`FingerStatus`.
    """

    activated: bool
    mode: GraspMode
    go: bool
    activation: ActivationStatus
    motion: MotionStatus
    fault: int
    fingers: dict[str, FingerStatus]

    def __post_init__(self) -> None:
        for name, kind in (("mode", GraspMode), ("activation", ActivationStatus),
                           ("motion", MotionStatus)):  # fmt: skip
            if type(getattr(self, name)) is not kind:
                object.__setattr__(self, name, kind(getattr(self, name)))
        if type(self.fault) is not int or not 0 <= self.fault <= BYTE_MAX:
            object.__setattr__(self, "fault", _as_int(self.fault, "fault", 0, BYTE_MAX))
        missing = [n for n in FINGERS if n not in self.fingers]
        if missing or len(self.fingers) != len(FINGERS):
            raise RegisterError(f"fingers: expected exactly {FINGERS}, got {sorted(self.fingers)}")

    @property
    def ready(self) -> bool:
        """Activated and not in the middle of an activation or mode change."""
        return self.activated and self.activation == ActivationStatus.DONE

    @property
    def fault_severity(self) -> FaultSeverity:
        return fault_severity(self.fault)

    @property
    def fault_message(self) -> str:
        return fault_description(self.fault)

    def positions(self, names: tuple[str, ...] = ("A", "B", "C")) -> list[int]:
        """Encoder positions (0..255) of the named fingers, in that order."""
        return [self.fingers[n].position for n in names]

    def summary(self) -> str:
        """One line for logs and error messages."""
        fingers = " ".join(
            f"{n}:{s.position}/{s.requested}({s.object.name.lower()})"
            for n, s in self.fingers.items()
        )
        return (
            f"activated={int(self.activated)} mode={self.mode.name.lower()} go={int(self.go)} "
            f"gIMC={self.activation.name.lower()} gSTA={self.motion.name.lower()} "
            f"fault={self.fault_message}; position/request {fingers}"
        )


def encode_status(status: GripperStatus) -> list[int]:
    """The 8 registers that carry ``status`` (used by the simulated gripper)."""
    values = {
        "gACT": int(status.activated),
        "gMOD": int(status.mode),
        "gGTO": int(status.go),
        "gIMC": int(status.activation),
        "gSTA": int(status.motion),
        "gFLT": status.fault,
    }
    for n, f in status.fingers.items():
        values.update({f"gDT{n}": int(f.object), f"gPR{n}": f.requested, f"gPO{n}": f.position})
        values[f"gCU{n}"] = f.current
    return bytes_to_registers(pack_fields(values, STATUS_FIELDS))


def decode_positions(
    registers: list[int], names: tuple[str, ...] = ("A", "B", "C")
) -> tuple[list[int], GraspMode]:
    """Only what the live loop reads from the 8 status registers: the encoder positions
    (gPO, 0..255) of the named fingers, in that order, and the grasping mode (gMOD).

    The same field map and register checks as :func:`decode_status`, without building the
    typed status (a live tick's read, where the full decode was a fifth of the round trip).
    """
    data = registers_to_bytes(registers, "status registers")
    try:
        pos = [data[_STATUS_AT[f"gPO{n}"].byte] for n in names]  # whole bytes
    except KeyError:
        raise RegisterError(f"fingers {list(names)}: expected some of {FINGERS}") from None
    mod = _STATUS_AT["gMOD"]
    return pos, _MODES[(data[mod.byte] >> mod.shift) & mod.max_value]


def decode_status(registers: list[int]) -> GripperStatus:
    """Parse the 8 status registers read from the gripper (FC04 at 0, or FC03 at 0x07D0)."""
    v = unpack_fields(registers_to_bytes(registers, "status registers"), STATUS_FIELDS)
    return GripperStatus(
        activated=bool(v["gACT"]),
        mode=GraspMode(v["gMOD"]),
        go=bool(v["gGTO"]),
        activation=ActivationStatus(v["gIMC"]),
        motion=MotionStatus(v["gSTA"]),
        fault=v["gFLT"],
        fingers={
            n: FingerStatus(v[f"gPR{n}"], v[f"gPO{n}"], v[f"gCU{n}"], ObjectStatus(v[f"gDT{n}"]))
            for n in FINGERS
        },
    )
