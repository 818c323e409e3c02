"""ROS message types gripstate reads and writes, registered in a ``rosbags`` typestore.

The Robotiq status message is not in any standard typestore; it is registered from its .msg
text, written here from the field list of ROS-Industrial ``robotiq``
(``robotiq_3f_gripper_articulated_msgs/msg/Robotiq3FGripperRobotInput.msg``, commit 45196f6):
22 ``uint8`` fields and no header, in the order of the gripper's status bytes (gACT .. gCUS; the
same bytes as :mod:`gripstate.hardware.robotiq_registers`). Everything else is a standard type
of the ROS 2 Humble store (``sensor_msgs/msg/JointState``, ``std_msgs/msg/*MultiArray``).

``rosbags`` is an optional dependency (the ``ros`` extra); it is imported inside functions.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

__all__ = [
    "ROBOTIQ_INPUT",
    "ROBOTIQ_INPUT_FIELDS",
    "ROBOTIQ_INPUT_MSG",
    "JOINT_STATE",
    "UINT16_ARRAY",
    "FLOAT32_ARRAY",
    "require_rosbags",
    "typestore",
    "joint_state",
    "float32_array",
    "uint16_array",
    "robotiq_input",
]

#: ROS 2 type name of the status message (ROS 1: the same without ``/msg``).
ROBOTIQ_INPUT = "robotiq_3f_gripper_articulated_msgs/msg/Robotiq3FGripperRobotInput"
#: The 22 fields, in the message's order.
ROBOTIQ_INPUT_FIELDS = (
    "gACT gMOD gGTO gIMC gSTA gDTA gDTB gDTC gDTS gFLT "
    "gPRA gPOA gCUA gPRB gPOB gCUB gPRC gPOC gCUC gPRS gPOS gCUS"
).split()
#: Its .msg text (no comments: the definition a bag embeds).
ROBOTIQ_INPUT_MSG = "".join(f"uint8 {f}\n" for f in ROBOTIQ_INPUT_FIELDS)

JOINT_STATE = "sensor_msgs/msg/JointState"
UINT16_ARRAY = "std_msgs/msg/UInt16MultiArray"
FLOAT32_ARRAY = "std_msgs/msg/Float32MultiArray"


def require_rosbags() -> None:
    """Raise a one-line error when the optional ``rosbags`` package is missing."""
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise ValueError(
            "reading and writing ROS bags needs the 'rosbags' package: pip install 'gripstate[ros]'"
        ) from None


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ROS 2 Humble typestore plus the Robotiq status message (cached, do not mutate)."""
    require_rosbags()
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(ROBOTIQ_INPUT_MSG, ROBOTIQ_INPUT))
    return store


def _stamp(store: Any, t_ns: int) -> Any:
    Time = store.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def joint_state(
    t_ns: int,
    names: list[str],
    position: np.ndarray,
    frame_id: str = "",
    store: Any | None = None,
) -> Any:
    """A ``sensor_msgs/msg/JointState`` with ``header.stamp = t_ns`` and positions only
    (velocity and effort empty, as the message allows)."""
    store = store or typestore()
    Header = store.types["std_msgs/msg/Header"]
    JointState = store.types[JOINT_STATE]
    return JointState(
        header=Header(stamp=_stamp(store, t_ns), frame_id=frame_id),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.zeros(0, dtype=np.float64),
        effort=np.zeros(0, dtype=np.float64),
    )


def _layout(store: Any, label: str, n: int) -> Any:
    Dim = store.types["std_msgs/msg/MultiArrayDimension"]
    Layout = store.types["std_msgs/msg/MultiArrayLayout"]
    return Layout(dim=[Dim(label=label, size=n, stride=n)], data_offset=0)


def float32_array(values: np.ndarray, label: str = "", store: Any | None = None) -> Any:
    """A ``std_msgs/msg/Float32MultiArray`` of one dimension labelled ``label``."""
    store = store or typestore()
    v = np.asarray(values, dtype=np.float32).ravel()
    return store.types[FLOAT32_ARRAY](layout=_layout(store, label, v.size), data=v)


def uint16_array(values: np.ndarray, label: str = "", store: Any | None = None) -> Any:
    """A ``std_msgs/msg/UInt16MultiArray`` of one dimension labelled ``label``."""
    store = store or typestore()
    v = np.asarray(values, dtype=np.uint16).ravel()
    return store.types[UINT16_ARRAY](layout=_layout(store, label, v.size), data=v)


def robotiq_input(store: Any | None = None, **fields: int) -> Any:
    """A status message; fields not given are 0 (e.g. ``robotiq_input(gPOA=120, gPOB=118)``)."""
    store = store or typestore()
    unknown = set(fields) - set(ROBOTIQ_INPUT_FIELDS)
    if unknown:
        raise ValueError(f"{ROBOTIQ_INPUT}: no fields {sorted(unknown)}")
    return store.types[ROBOTIQ_INPUT](**{f: int(fields.get(f, 0)) for f in ROBOTIQ_INPUT_FIELDS})
