"""A steppable grasp simulation: the MuJoCo scene of one grasp, driven by motor requests.

:func:`gripstate.sim.grasp.run_grasp` runs a whole grasp at once with a fixed closing ramp.
:class:`GraspTwin` builds the same scene (same hand variations, object draw, placement,
transmission and taxel model as :mod:`gripstate.sim.experiment`) and advances it one control
tick (``PhysicsParams.control_period_s``, 4 ms) at a time, each finger's motor following a
request (position, speed, force) that can change at any tick. It is the physics of
``gripstate gripper serve-sim --physics`` (:mod:`gripstate.hardware.physics_twin`, which paces
it to the wall clock behind the Modbus server); this module knows nothing about Modbus.

Motor law (gripstate's own, per finger; the rates and the force scale are demo values, not
measurements of a real gripper):

* the commanded motor position ``g_cmd`` (counts) moves toward the requested position at
  ``rate(speed) = min_rate + (max_rate - min_rate) * speed / 255`` counts/s (updated at the
  end of each control tick, so a twin commanded at the offline simulator's closing speed
  reproduces :func:`gripstate.sim.grasp.run_grasp` step for step; a test checks it);
* the drive tendon's target is the cam of ``g_cmd`` (:class:`gripstate.sim.mjcf.Cam`);
* closing, the motor advances toward the target only as far as the tendon force stays below
  the stall force, ``force_limit_nm * (min_force_fraction + (1 - min_force_fraction) *
  force / 255)``, and never runs backwards (a worm gear: an object pushing a finger does not
  open it) -- the offline simulator's law, whose stall force is the one at force = 255;
* opening (the target below the motor), the motor follows the target (the springs open);
* the reported position (gPO) is the inverse cam of the actual tendon length, rounded to a
  count, as in the offline simulator; the current (gCU, uncalibrated) is
  ``100 * tendon force / force_limit_nm``, clipped to 0..255;
* a finger is *stalled* when its target runs more than ``stall_lag_rad`` ahead of its motor
  (the finger cannot follow): object status "stopped by contact while closing"; otherwise it
  is "at the request" once ``g_cmd`` has reached the request, "moving" before.

Taxels: every sensor period (``ticks_per_row`` control ticks, 20 ms) the pads' normal forces
averaged over the period go through the velostat model of :mod:`gripstate.sim.sensors`
(per-sensor gains of the hand times a per-grasp part, ADC noise) to raw ADC counts -- what the
taxel board sends, before any zeroing. The play hysteresis of ``TaxelParams`` needs the whole
force history and is not supported here (refused).

Truth: :meth:`GraspTwin.true_q` is the joint angles ``(F, J)`` rad at the current tick; a
:class:`TruthWriter` writes them as JSON lines as they go (format below), and
:func:`truth_dataset` / :func:`join_truth` turn such a file into gripstate datasets.

Truth file (``"format": "gripstate-twin-truth"``, version 1), one JSON object per line: a
header ``{"format", "format_version", "hand", "rate_hz", "control_period_s", "object",
"provenance"}``, then one line per control tick ``{"step": k, "t": sim seconds, "time": Unix
seconds, "q": [F*J rad], "g": [F counts reported]}`` with, on ticks that end a sensor period,
``"sample": n, "adc": [F*S counts]``, and, on a tick whose angles leave the hand's limits by
more than the dataset format's margin (a contact blow-up, which a live twin cannot simulate
again), ``"physics_failure": "B1 = -0.216 rad"``: the readers give such a tick no truth
(NaN); and command lines ``{"step": k, "time": ..., "command":
{"position": [..], "speed": [..], "force": [..]}}`` when the requests change.
"""

from __future__ import annotations

import json
import math
import os
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import mujoco
import numpy as np
import pandas as pd

from gripstate.dataset.io import Dataset
from gripstate.dataset.schema import (
    GRASP,
    OBJECT,
    TIME,
    DatasetError,
    DatasetMetadata,
    check_header_rate,
    check_header_version,
)
from gripstate.hand import ROBOTIQ_3F, Hand
from gripstate.sensing import ZERO_SAMPLES, condition_grasp
from gripstate.sim.experiment import ExperimentConfig, limit_violation, place_object, plan_grasps
from gripstate.sim.grasp import Handles, build_model, initial_pose
from gripstate.sim.mjcf import Cam
from gripstate.sim.sensors import effective_force, taxel_voltage

__all__ = [
    "TRUTH_FORMAT",
    "TwinConfig",
    "GraspTwin",
    "FingerState",
    "TruthWriter",
    "is_truth_file",
    "read_truth",
    "Truth",
    "truth_dataset",
    "join_truth",
]

TRUTH_FORMAT = "gripstate-twin-truth"
TRUTH_VERSION = 1
CURRENT_PER_STALL = 100.0  # gCU counts at the nominal stall force (uncalibrated, like the real one)
JOIN_GENERATOR = "gripstate twin-join"
TRUTH_GENERATOR = "gripstate twin-dataset"


@dataclass(frozen=True)
class TwinConfig:
    """What the physics twin simulates (saved in its truth file).

    Attributes:
        object_name: one of the simulator's objects, or ``"none"`` (free closing in the air).
        seed: the experiment seed: the hand's variations come from ``[seed, 0]`` and the
            object's draw from ``[seed, 1, 0]``, so hand, object and placement are those of
            grasp 0 of ``gripstate simulate --objects NAME --grasps-per-object 1 --seed S``;
            the taxel noise comes from ``[seed, 2, 0]`` drawn sample by sample (not the same
            draws as that grasp's).
        fixed_object: weld the object in place.
        min_rate_counts_per_s, max_rate_counts_per_s: motor speed at rSP = 0 and 255.
        min_force_fraction: stall force at rFR = 0 as a fraction of the one at 255.
        stall_lag_rad: target ahead of the motor by more than this = stalled (tendon rad).
        experiment: everything else (timestep, control period, taxel and finger models).
    """

    object_name: str = "soda_can"
    seed: int = 0
    fixed_object: bool = False
    min_rate_counts_per_s: float = 20.0
    max_rate_counts_per_s: float = 150.0
    min_force_fraction: float = 0.4
    stall_lag_rad: float = 0.005
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)

    def __post_init__(self) -> None:
        if not 0 < self.min_rate_counts_per_s <= self.max_rate_counts_per_s:
            raise ValueError(
                "TwinConfig: expected 0 < min_rate_counts_per_s <= max_rate_counts_per_s, got "
                f"{self.min_rate_counts_per_s}, {self.max_rate_counts_per_s}"
            )
        if not 0 < self.min_force_fraction <= 1:
            raise ValueError(
                f"TwinConfig.min_force_fraction: expected (0, 1], got {self.min_force_fraction}"
            )
        if not self.stall_lag_rad > 0:
            raise ValueError(f"TwinConfig.stall_lag_rad: expected > 0, got {self.stall_lag_rad}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"TwinConfig.seed: expected an integer >= 0, got {self.seed!r}")
        if self.experiment.taxel.hysteresis_n > 0:
            raise ValueError(
                "TwinConfig: taxel hysteresis_n > 0 is not supported by the step-wise twin"
            )
        if self.object_name != "none":
            ExperimentConfig(objects=(self.object_name,))  # raises naming an unknown object

    def rate(self, speed: np.ndarray) -> np.ndarray:
        """Motor speed, counts/s, for rSP values 0..255."""
        lo, hi = self.min_rate_counts_per_s, self.max_rate_counts_per_s
        return lo + (hi - lo) * np.asarray(speed, dtype=np.float64) / 255.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "object_name": self.object_name,
            "seed": self.seed,
            "fixed_object": self.fixed_object,
            "min_rate_counts_per_s": self.min_rate_counts_per_s,
            "max_rate_counts_per_s": self.max_rate_counts_per_s,
            "min_force_fraction": self.min_force_fraction,
            "stall_lag_rad": self.stall_lag_rad,
            "experiment": self.experiment.to_dict(),
        }


@dataclass
class FingerState:
    """One finger as the gripper would report it (``gPO``, ``gCU``, ``gDT``)."""

    position: int  # counts
    current: int  # counts, uncalibrated
    status: str  # "moving", "contact_closing" or "at_request"


class GraspTwin:
    """The scene of one grasp, advanced one control tick at a time (no I/O, no clock).

    Args:
        config: object, seed, motor law (see the module docstring).
        hand: the hand (finger, joint and sensor order of every array).
    """

    def __init__(self, config: TwinConfig | None = None, hand: Hand = ROBOTIQ_3F) -> None:
        self.config = config = config or TwinConfig()
        self.hand = hand
        name = config.object_name
        exp = replace(
            config.experiment,
            objects=(name if name != "none" else "soda_can",),
            grasps_per_object=1,
            seed=config.seed,
            fixed_objects=config.fixed_object,
        )
        plan = plan_grasps(exp, hand)[0]
        w = plan.world
        self.physics = w.physics
        if name == "none":
            self.object_info: dict[str, Any] | None = None
            model = build_model(hand, w.mp, None, False, w.physics.hand_height_m)
        else:
            obj, model, redraws = place_object(exp, hand, plan)
            self.object_info = {**obj.to_dict(), "placement_redraws": redraws}
        self.model = model
        self.data = mujoco.MjData(model)
        self.h = Handles.resolve(model, hand)
        self.cams = [
            Cam.for_finger(f, w.mp.finger(i), hand.motor_closed) for i, f in enumerate(hand.fingers)
        ]
        self.n_sub = int(round(w.physics.control_period_s / model.opt.timestep))
        self.dt_s = self.n_sub * model.opt.timestep
        self.ticks_per_sample = w.physics.ticks_per_row
        F = hand.n_fingers
        self.stall_nm = np.array([w.mp.finger(i).force_limit_nm for i in range(F)])
        self.kp = np.array([w.mp.finger(i).kp for i in range(F)])
        self.kv = np.array([w.mp.finger(i).kv for i in range(F)])
        self.taxel = w.taxel
        rng = np.random.default_rng([config.seed, 2, 0])
        self._rng = rng
        self._gains = w.gains * np.exp(rng.normal(0.0, w.taxel.grasp_gain_sd, size=w.gains.shape))
        self._full = float(2**w.taxel.adc_bits - 1)

        g_open = float(hand.motor_open)
        self.g_cmd = np.full(F, g_open)
        self.request = np.full(F, g_open)
        self.speed = np.zeros(F)
        self.force = np.full(F, 255.0)
        self._ramp_from = (self.g_cmd.copy(), 0)  # (g_cmd, tick) where the current ramp began
        self.motor = np.array([c.target(g_open) for c in self.cams])
        self.data.qpos[self.h.qpos_adr] = initial_pose(hand, g_open)
        self.data.ctrl[self.h.actuator] = self.motor
        mujoco.mj_forward(model, self.data)
        for _ in range(int(round(w.physics.settle_s / self.dt_s))):  # at rest before t = 0
            mujoco.mj_step(model, self.data, nstep=self.n_sub)
        self.step_index = 0
        self.sample_index = 0
        self._force_acc = np.zeros((F, hand.n_sensors))
        self.last_adc = self._adc(self.data.sensordata[self.h.touch_adr].copy())
        self.warnings = 0

    # ---- requests -------------------------------------------------------------------------
    def command(self, position: np.ndarray, speed: np.ndarray, force: np.ndarray) -> None:
        """Set every finger's request: position (counts 0..255; below ``hand.motor_open`` means
        fully open), speed and force (0..255)."""
        # below the hand's open position (6 counts on the Robotiq) the fingers are fully open
        request = np.clip(np.asarray(position, dtype=np.float64), self.hand.motor_open, 255.0)
        speed = np.clip(np.asarray(speed, dtype=np.float64), 0.0, 255.0)
        if not (np.array_equal(request, self.request) and np.array_equal(speed, self.speed)):
            self._ramp_from = (self.g_cmd.copy(), self.step_index)  # a new ramp starts here
        self.request, self.speed = request, speed
        self.force = np.clip(np.asarray(force, dtype=np.float64), 0.0, 255.0)

    def hold(self) -> None:
        """Stop the motors where they are (a worm gear: the fingers keep their squeeze): the
        command and the request become the motor's own position (inverse cam)."""
        g = np.array(
            [float(c.motor_position(m)) for c, m in zip(self.cams, self.motor, strict=True)]
        )
        self.g_cmd, self.request = g, g.copy()
        self._ramp_from = (g.copy(), self.step_index)

    # ---- stepping -------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated seconds since the twin was made (after its settling)."""
        return self.step_index * self.dt_s

    def stall_force(self) -> np.ndarray:
        """(F,) stall force of each motor under its force request, tendon units (N m)."""
        f = self.config.min_force_fraction
        return self.stall_nm * (f + (1.0 - f) * self.force / 255.0)

    def step(self) -> np.ndarray | None:
        """Advance one control tick. Returns the taxel sample ``(F, S)`` ADC counts when this
        tick ends a sensor period, else None."""
        d, h = self.data, self.h
        target = np.array([float(c.target(g)) for c, g in zip(self.cams, self.g_cmd, strict=True)])
        length, velocity = d.ten_length[h.tendon], d.ten_velocity[h.tendon]
        reach = length + (self.stall_force() + self.kv * velocity) / self.kp
        closing = target >= self.motor
        self.motor = np.where(closing, np.maximum(self.motor, np.minimum(target, reach)), target)
        self._target = target
        d.ctrl[h.actuator] = self.motor
        mujoco.mj_step(self.model, d, nstep=self.n_sub)
        self.step_index += 1
        # the command moves after the tick, so tick k drives the cam of g_cmd after k ticks of
        # motion (the offline simulator's order: its ramp is evaluated at the tick's start)
        g0, k0 = self._ramp_from
        travel = self.config.rate(self.speed) * ((self.step_index - k0) * self.dt_s)
        self.g_cmd = np.where(
            self.request >= g0,
            np.minimum(self.request, g0 + travel),
            np.maximum(self.request, g0 - travel),
        )
        self._force_acc += d.sensordata[h.touch_adr]
        if self.step_index % self.ticks_per_sample:
            return None
        force = self._force_acc / self.ticks_per_sample
        self._force_acc[:] = 0.0
        self.sample_index += 1
        self.last_adc = self._adc(force)
        return self.last_adc

    def _adc(self, force_n: np.ndarray) -> np.ndarray:
        p = self.taxel
        v = taxel_voltage(effective_force((force_n * self._gains)[None], p)[0], p)
        noise = self._rng.normal(0.0, p.adc_noise_lsb, size=v.shape)
        return np.clip(np.rint(self._full * v + noise), 0, self._full).astype(np.int64)

    # ---- what the gripper reports ---------------------------------------------------------
    def reported_g(self) -> np.ndarray:
        """(F,) motor positions the gripper reports (gPO), counts, integers as floats."""
        lengths = self.data.ten_length[self.h.tendon]
        return np.array(
            [np.rint(c.motor_position(x)) for c, x in zip(self.cams, lengths, strict=True)]
        )

    def fingers(self) -> list[FingerState]:
        """gPO, gCU and gDT of every finger (see the module docstring)."""
        d, h = self.data, self.h
        stretch = self.motor - d.ten_length[h.tendon]
        tension = self.kp * stretch - self.kv * d.ten_velocity[h.tendon]
        current = np.clip(np.rint(CURRENT_PER_STALL * tension / self.stall_nm), 0, 255)
        target = getattr(self, "_target", self.motor)
        stalled = target - self.motor > self.config.stall_lag_rad
        arrived = np.abs(self.request - self.g_cmd) < 1e-9
        g = self.reported_g()
        out = []
        for i in range(self.hand.n_fingers):
            if stalled[i] and self.request[i] > g[i]:
                status = "contact_closing"
            elif arrived[i] and not stalled[i]:
                status = "at_request"
            else:
                status = "moving"
            out.append(FingerState(int(g[i]), int(current[i]), status))
        return out

    def true_q(self) -> np.ndarray:
        """(F, J) true joint angles now, rad."""
        return self.data.qpos[self.h.qpos_adr].copy()

    def physics_failure(self) -> str | None:
        """``"B1 = -0.216 rad"`` when a joint is outside the hand's limits by more than the
        dataset format's margin now (a contact blow-up: the offline simulator simulates such a
        grasp again with a redrawn object; a live twin cannot, so its truth file flags the
        tick and the readers drop that truth), else None."""
        bad = limit_violation(self.hand, self.true_q()[None])
        return None if bad is None else bad[1]

    def describe(self) -> dict[str, Any]:
        """Provenance of the twin: its configuration, object as placed, model and versions."""
        from gripstate.provenance import versions

        return {
            "generator": "gripstate.sim.twin",
            "config": self.config.to_dict(),
            "object": self.object_info,
            "sensor_gains": np.round(self._gains, 6).tolist(),
            "versions": versions(("gripstate", "numpy", "mujoco")),
        }


class TruthWriter:
    """Writes a twin's truth file as it goes (format in the module docstring).

    Lines are written to the OS at least every ``flush_every_s`` of wall time; a killed
    server loses at most that much. ``path`` must not exist unless ``overwrite`` and it is a
    truth file (known by its header).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        twin: GraspTwin,
        overwrite: bool = False,
        flush_every_s: float = 0.25,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise FileExistsError(f"{self.path}: already exists (pass --overwrite)")
            if _header_format(self.path) != TRUTH_FORMAT:
                raise ValueError(
                    f"{self.path}: exists and is not a twin truth file (no header with format "
                    f"{TRUTH_FORMAT!r}); refusing to replace it"
                )
        self.hand = twin.hand
        self._f: IO[str] = self.path.open("w", encoding="utf-8")
        self._lock = threading.Lock()
        self._last_flush = -math.inf
        self.flush_every_s = flush_every_s
        self.physics_failures = 0  # ticks flagged "physics_failure" so far
        header = {
            "format": TRUTH_FORMAT,
            "format_version": TRUTH_VERSION,
            "hand": twin.hand.name,
            "rate_hz": 1.0 / (twin.dt_s * twin.ticks_per_sample),
            "control_period_s": twin.dt_s,
            "object": twin.config.object_name,
            "provenance": twin.describe(),
        }
        self._write(header, wall=None)

    def _write(self, obj: dict[str, Any], wall: float | None) -> None:
        with self._lock:
            self._f.write(json.dumps(obj, separators=(",", ":")) + "\n")
            if wall is None or wall - self._last_flush >= self.flush_every_s:
                self._f.flush()
                self._last_flush = -math.inf if wall is None else wall

    def tick(self, twin: GraspTwin, wall: float, adc: np.ndarray | None) -> None:
        """One control tick's line: ``wall`` is the Unix time this physics state stands for."""
        line: dict[str, Any] = {
            "step": twin.step_index,
            "t": round(twin.time_s, 6),
            "time": round(wall, 6),
            "q": np.round(twin.true_q().ravel(), 6).tolist(),
            "g": twin.reported_g().astype(int).tolist(),
        }
        if adc is not None:
            line["sample"] = twin.sample_index
            line["adc"] = np.asarray(adc).ravel().astype(int).tolist()
        bad = twin.physics_failure()
        if bad is not None:
            line["physics_failure"] = bad
            self.physics_failures += 1
        self._write(line, wall)

    def command(self, twin: GraspTwin, wall: float) -> None:
        self._write(
            {
                "step": twin.step_index,
                "time": round(wall, 6),
                "command": {
                    "position": twin.request.tolist(),
                    "speed": twin.speed.tolist(),
                    "force": twin.force.tolist(),
                },
            },
            wall,
        )

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.flush()
                os.fsync(self._f.fileno())
                self._f.close()


def is_truth_file(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a file whose first line is a twin truth header."""
    path = Path(path)
    return path.is_file() and _header_format(path) == TRUTH_FORMAT


def _header_format(path: Path) -> str | None:
    try:
        with path.open(encoding="utf-8") as f:
            return json.loads(f.readline()).get("format")
    except (OSError, ValueError, AttributeError):
        return None


@dataclass
class Truth:
    """A truth file read back: per control tick arrays, and the taxel samples.

    Attributes:
        header: the first line.
        time: (K,) Unix seconds of each control tick's state.
        t: (K,) simulated seconds.
        q: (K, F, J) true joint angles, rad.
        g: (K, F) reported motor positions, counts.
        sample_rows: (M,) indices into the ticks of the ticks that carry a taxel sample.
        adc: (M, F, S) raw taxel counts of those samples.
        valid: (K,) False on ticks flagged ``physics_failure`` (their ``q`` is not a pose).
    """

    header: dict[str, Any]
    time: np.ndarray
    t: np.ndarray
    q: np.ndarray
    g: np.ndarray
    sample_rows: np.ndarray
    adc: np.ndarray
    valid: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.valid is None:
            self.valid = np.ones(len(self.time), dtype=bool)

    @property
    def q_valid(self) -> np.ndarray:
        """(K, F, J) ``q`` with NaN on the ticks flagged as physics failures."""
        return np.where(self.valid[:, None, None], self.q, np.nan)


def read_truth(path: str | os.PathLike[str], hand: Hand = ROBOTIQ_3F) -> Truth:
    """Read a truth file; a last line cut in half (the server was killed) is dropped.

    Raises:
        DatasetError: not a truth file, another hand, or a malformed line (named by number).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such truth file")
    F, J, S = hand.n_fingers, hand.n_joints, hand.n_sensors
    times, ts, qs, gs, rows, adcs, valid = [], [], [], [], [], [], []
    try:
        with path.open(encoding="utf-8") as f:
            lines = f.read().split("\n")
    except UnicodeDecodeError as e:
        raise DatasetError(
            f"{path}: not a text file (byte {e.start} is not UTF-8); expected the JSON lines "
            "of a twin's truth (serve-sim --physics --truth)"
        ) from None
    try:
        header = json.loads(lines[0])
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != TRUTH_FORMAT:
        raise DatasetError(f"{path}: line 1: expected a header with format {TRUTH_FORMAT!r}")
    if header.get("hand") != hand.name:
        raise DatasetError(
            f"{path}: the truth is of hand {header.get('hand')!r}, not {hand.name!r}"
        )
    check_header_version(header, TRUTH_VERSION, f"{path}: line 1")
    for key in ("rate_hz", "control_period_s"):
        if key in header:  # both are written; an older file may lack the period
            check_header_rate(header, key, f"{path}: line 1")
    body = lines[1:]
    for n, text in enumerate(body, start=2):
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except ValueError:
            if n == len(lines) or (n == len(lines) - 1 and not lines[-1]):
                break  # the last line, cut in half
            raise DatasetError(f"{path}: line {n}: not a JSON object") from None
        if not isinstance(obj, dict):
            raise DatasetError(f"{path}: line {n}: not a JSON object (got {type(obj).__name__})")
        if "command" in obj:
            continue
        try:
            q = np.asarray(obj["q"], dtype=np.float64).reshape(F, J)
            g = np.asarray(obj["g"], dtype=np.float64).reshape(F)
            times.append(float(obj["time"]))
            ts.append(float(obj["t"]))
        except (KeyError, TypeError, ValueError):
            raise DatasetError(
                f"{path}: line {n}: expected fields time, t, q ({F * J} angles), g ({F} counts)"
            ) from None
        qs.append(q)
        gs.append(g)
        valid.append("physics_failure" not in obj)
        if "adc" in obj:
            rows.append(len(qs) - 1)
            adcs.append(np.asarray(obj["adc"], dtype=np.float64).reshape(F, S))
    if not qs:
        raise DatasetError(f"{path}: holds no ticks")
    time = np.asarray(times)
    if np.any(np.diff(time) <= 0):
        raise DatasetError(f"{path}: the tick times are not strictly increasing")
    return Truth(
        header,
        time,
        np.asarray(ts),
        np.stack(qs),
        np.stack(gs),
        np.asarray(rows, dtype=np.int64),
        np.stack(adcs) if adcs else np.zeros((0, F, S)),
        np.asarray(valid, dtype=bool),
    )


def _interp_q(truth: Truth, at: np.ndarray) -> np.ndarray:
    """(N, F, J) truth linearly interpolated at Unix times ``at`` (N,); NaN outside the file
    and next to a tick flagged as a physics failure (the interpolation would use it)."""
    K, F, J = truth.q.shape
    flat = truth.q_valid.reshape(K, F * J)
    out = np.stack(
        [np.interp(at, truth.time, flat[:, c], left=np.nan, right=np.nan) for c in range(F * J)],
        axis=1,
    )
    return out.reshape(len(at), F, J)


def join_truth(
    recording: Dataset, truth: Truth, offset_s: float = 0.0, source: str = "<joined>"
) -> Dataset:
    """A live recording with the twin's true angles in its ``q_*`` columns.

    Each row's truth is the twin's joint angles linearly interpolated at the row's
    ``wall_time`` + ``offset_s`` (the Unix time the live tick started; both programs read the
    same clock on one machine); rows outside the truth file's time span get NaN. The
    recording's ``qhat_*`` (the live estimate) and every other column are kept.

    Raises:
        DatasetError: the recording has no ``wall_time`` column (not a live recording).
    """
    frame = recording.frame.copy()
    if "wall_time" not in frame:
        raise DatasetError(
            f"{recording.source}: no wall_time column (is it a `gripstate live --record` "
            "recording?)"
        )
    hand = recording.hand
    q = _interp_q(truth, frame["wall_time"].to_numpy(np.float64) + offset_s)
    for fi, f in enumerate(hand.fingers):
        for ji, j in enumerate(f.joints):
            frame[hand.q_column(f.name, j.name)] = q[:, fi, ji]
    meta = recording.metadata
    prov = {
        "generator": JOIN_GENERATOR,
        "recording": meta.provenance,
        "truth": truth.header,
        "join": {
            "method": "linear interpolation of the twin's per-tick truth at wall_time + offset",
            "offset_s": offset_s,
            "rows_with_truth": int(np.isfinite(q[:, 0, 0]).sum()),
            "physics_failure_ticks": int((~truth.valid).sum()),
            "rows": len(frame),
        },
    }
    units = dict(meta.units)
    units["q"] = "rad, the physics twin's true joint angles at the tick's wall_time"
    new = DatasetMetadata(
        hand=hand,
        sensor_rate_hz=meta.sensor_rate_hz,
        ground_truth_rate_hz=1.0 / float(truth.header.get("control_period_s", 0.004)),
        units=units,
        provenance=prov,
    )
    return Dataset(frame, new, source=source)


def truth_dataset(
    truth: Truth,
    hand: Hand = ROBOTIQ_3F,
    start_time: float | None = None,
    end_time: float | None = None,
    grasp: str = "twin-000",
    object_name: str | None = None,
) -> Dataset:
    """The twin's own view of the grasp as a gripstate dataset (the offline reference).

    One row per taxel sample (the sensor period, 50 Hz of simulated time) whose Unix time is in
    ``[start_time, end_time]``: ``g_*`` as reported at that tick, ``c_*`` from the raw counts
    conditioned as the simulator does (:func:`gripstate.sensing.condition_grasp`, zeroed on
    the first row and the samples before it), ``q_*`` the true angles (no camera model), and
    ``wall_time``. This is what a reader with no latency and no lost samples would record.
    """
    rows = truth.sample_rows
    tt = truth.time[rows]
    keep = np.ones(rows.size, dtype=bool)
    if start_time is not None:
        keep &= tt >= start_time - 1e-9
    if end_time is not None:
        keep &= tt <= end_time + 1e-9
    idx = np.flatnonzero(keep)
    if idx.size < 2:
        span = f"{tt[0]:.3f}..{tt[-1]:.3f}" if tt.size else "none"
        want = "..".join("-" if x is None else str(x) for x in (start_time, end_time))
        raise DatasetError(
            "twin truth: fewer than 2 taxel samples in the "
            f"requested time span (Unix s {want}; the truth's samples span {span}): is it this "
            "session's truth?"
        )
    first = int(idx[0])
    pre = max(0, first - (ZERO_SAMPLES - 1))
    adc = truth.adc[pre : idx[-1] + 1]
    full = float(2 ** int(_adc_bits(truth)) - 1)
    c = condition_grasp(adc, first - pre, full, ZERO_SAMPLES)[idx - first]
    r = rows[idx]
    t = truth.t[r] - truth.t[r[0]]
    n = idx.size
    cols: dict[str, Any] = {
        GRASP: [grasp] * n,
        OBJECT: [object_name or str(truth.header.get("object", "unknown"))] * n,
        TIME: np.round(t, 9),
    }
    for fi, f in enumerate(hand.fingers):
        cols[hand.g_column(f.name)] = truth.g[r, fi]
    for fi, f in enumerate(hand.fingers):
        for si, s in enumerate(f.sensors):
            cols[hand.c_column(f.name, s)] = c[:, fi, si]
    for fi, f in enumerate(hand.fingers):
        for ji, j in enumerate(f.joints):
            cols[hand.q_column(f.name, j.name)] = truth.q_valid[r, fi, ji]
    cols["wall_time"] = truth.time[r]
    meta = DatasetMetadata(
        hand=hand,
        sensor_rate_hz=float(truth.header.get("rate_hz", 50.0)),
        ground_truth_rate_hz=float(truth.header.get("rate_hz", 50.0)),
        provenance={
            "generator": TRUTH_GENERATOR,
            "truth": truth.header,
            "span": {"start_time": start_time, "end_time": end_time, "rows": n},
            "physics_failure_ticks": int((~truth.valid).sum()),
        },
    )
    return Dataset(pd.DataFrame(cols), meta, source="<twin truth>")


def _adc_bits(truth: Truth) -> int:
    try:
        return int(truth.header["provenance"]["config"]["experiment"]["taxel"]["adc_bits"])
    except (KeyError, TypeError, ValueError):
        return 10
