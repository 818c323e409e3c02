"""Helpers of the ROS tests: a simulated session written as ROS 1 / ROS 2 bags by rosbags'
own writers (imported as a module: the test folders have no packages)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gripstate.dataset import Dataset
from gripstate.hand import ROBOTIQ_3F
from gripstate.ros import conventions
from gripstate.ros.messages import (
    JOINT_STATE,
    ROBOTIQ_INPUT,
    UINT16_ARRAY,
    joint_state,
    robotiq_input,
    typestore,
    uint16_array,
)

HAND = ROBOTIQ_3F
BAG_START_NS = 1_700_000_000_000_000_000  # an ordinary wall-clock epoch
STATUS_PERIOD_NS = 10_000_000  # the status at 100 Hz
STATUS_OFFSET_NS = 4_000_000  # the first status 4 ms after the first sample
TAXEL_OFFSET_NS = 3_000_000  # taxel lines 3 ms after the sample
TRUTH_OFFSET_NS = 7_000_000  # joint states 7 ms after the sample
OPEN_S = 0.5  # the hand reopens over 0.5 s between grasps
GAP_S = 0.3  # and rests open 0.3 s
TAXEL_ZERO_COUNTS = np.array([40, 55, 61, 38, 72, 45, 50, 66, 58])  # unloaded ADC levels
SCISSOR_COUNTS = 137  # basic mode


@dataclass
class Session:
    """The simulated grasps laid end to end in bag time.

    Attributes:
        t_ns: (N,) the sample times in the bag, ns (opening and rest rows included).
        g: (N, F) counts; c: (N, F*S) in [0, 1]; q: (N, F, J) rad, NaN where no truth is sent.
        grasp_rows: per simulated grasp, its (first, last + 1) rows in these arrays.
    """

    t_ns: np.ndarray
    g: np.ndarray
    c: np.ndarray
    q: np.ndarray
    grasp_rows: list[tuple[int, int]]


def session_from(ds: Dataset, period_s: float = 0.02) -> Session:
    """Each grasp, then (between grasps) the hand reopening linearly to g = 6 with no contact,
    then resting open."""
    h = ds.hand
    ts, gs, cs, qs, rows = [], [], [], [], []
    t = 0.0
    n = 0
    seqs = ds.sequences()
    for i, seq in enumerate(seqs):
        T = len(seq.t)
        g = seq.g.reshape(T, -1)
        c = seq.c.reshape(T, -1)
        q = seq.q.reshape(T, h.n_fingers, h.n_joints)
        ts.append(t + seq.t)
        gs.append(g)
        cs.append(c)
        qs.append(q)
        rows.append((n, n + T))
        n += T
        t = t + seq.t[-1] + period_s
        if i == len(seqs) - 1:
            break
        k = int(round((OPEN_S + GAP_S) / period_s))
        u = np.clip(np.arange(1, k + 1) * period_s / OPEN_S, 0, 1)[:, None]
        ts.append(t + np.arange(k) * period_s)
        gs.append(np.round(g[-1] * (1 - u) + 6.0 * u))
        cs.append(np.zeros((k, c.shape[1])))
        qs.append(np.full((k, h.n_fingers, h.n_joints), np.nan))
        n += k
        t = t + k * period_s
    t_ns = BAG_START_NS + np.round(np.concatenate(ts) * 1e9).astype(np.int64)
    return Session(t_ns, np.concatenate(gs), np.concatenate(cs), np.concatenate(qs), rows)


def _messages(s: Session) -> list[tuple[str, str, int, object]]:
    """(topic, type, time ns, message) of the whole session, in time order."""
    store = typestore()
    m = conventions.joint_map(HAND)
    out = []
    # status at 100 Hz: the motor position interpolated between samples, as integers
    t_status = np.arange(s.t_ns[0] + STATUS_OFFSET_NS, s.t_ns[-1], STATUS_PERIOD_NS)
    rel = (s.t_ns - s.t_ns[0]) / 1e9
    for t in t_status:
        x = (t - s.t_ns[0]) / 1e9
        g = [int(round(np.interp(x, rel, s.g[:, i]))) for i in range(HAND.n_fingers)]
        msg = robotiq_input(store, gACT=1, gGTO=1, gIMC=3, gPOA=g[0], gPOB=g[1], gPOC=g[2],
                            gPOS=SCISSOR_COUNTS)
        out.append(("/Robotiq3FGripperRobotInput", ROBOTIQ_INPUT, int(t), msg))
    zero = TAXEL_ZERO_COUNTS.astype(float)
    for t, c in zip(s.t_ns, s.c, strict=True):
        raw = np.round(zero + c * (1023 - zero))
        msg = uint16_array(raw, "", store)
        out.append(("/taxels", UINT16_ARRAY, int(t) + TAXEL_OFFSET_NS, msg))
    for t, q in zip(s.t_ns, s.q, strict=True):
        if np.isnan(q).any():
            continue
        stamp = int(t) + TRUTH_OFFSET_NS
        pos = conventions.to_ros(q, m)
        msg = joint_state(stamp, list(m.names), pos, store=store)
        out.append(("/joint_states", JOINT_STATE, stamp + 1_000_000, msg))  # received 1 ms later
    out.sort(key=lambda x: x[2])
    return out


def write_ros2_bag(
    s: Session, path: Path, storage: str = "mcap", late_copy_ns: int | None = None
) -> Path:
    """A ROS 2 bag folder written by ``rosbags.rosbag2.Writer``; ``late_copy_ns``: each
    topic's last message once more, that long after (a clock that jumped)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    messages = _messages(s)
    if late_copy_ns is not None:
        last = {m[0]: m for m in messages}  # topic -> its last message
        messages += [(tp, ty, t + late_copy_ns, msg) for tp, ty, t, msg in last.values()]
        messages.sort(key=lambda x: x[2])
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, typ, t, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], t, store.serialize_cdr(msg, typ))
    return path


def write_ros1_bag(s: Session, path: Path) -> Path:
    """A ROS 1 bag written by ``rosbags.rosbag1.Writer`` (types in their ROS 1 names)."""
    from rosbags.rosbag1 import Writer

    store = typestore()
    with Writer(path) as w:
        conns = {}
        for topic, typ, t, msg in _messages(s):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], t, store.serialize_ros1(msg, typ))
    return path
