"""The paper's experiment (section V) as a simulated dataset.

``simulate(config)`` grasps every object ``grasps_per_object`` times: each grasp starts fully
open, closes slowly and ends when no finger moves; it records the motor positions, the nine
taxels and the camera rig's ground truth, and returns a :class:`gripstate.dataset.Dataset`
whose metadata carries the seed, the resolved configuration, the model parameters, every
grasp's object parameters and outcome, and the software versions. ``simulate_to`` writes a
dataset folder as it goes (:mod:`.corpus`) and can resume it.

Randomness: one seed drives everything. The hand's own variations (per-finger transmission,
per-sensor gains) are drawn from ``[seed, 0]``; grasp ``i``'s object from ``[seed, 1, i]`` (a
placement that cannot be made is redrawn from ``[seed, 1, i, k]``, k = 1, 2, ...; a grasp
whose recorded joint angles leave the hand's limits by more than the dataset format allows, a
contact blow-up of the physics, is simulated again with its object redrawn from
``[seed, 4, i, r]``, r = 1, 2, ..., and counted in its record) and its
sensor and camera noise from ``[seed, 2, i]``; with domain randomisation (``randomize``) grasp
``i``'s own hand, sensor law, motion and camera from ``[seed, 3, i]`` (:mod:`.randomize`).
Grasps are independent, so the dataset does not depend on the executor or its workers.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from gripstate.config import config_from_dict
from gripstate.dataset.io import Dataset, check_replaceable, write_dataset
from gripstate.dataset.schema import (
    GRASP,
    JOINT_LIMIT_MARGIN_RAD,
    OBJECT,
    PHASE,
    TIME,
    DatasetMetadata,
)
from gripstate.hand import ROBOTIQ_3F, Hand
from gripstate.sim.episodes import EPISODE_KINDS
from gripstate.sim.grasp import (
    PhysicsParams,
    PlacementError,
    closing_axis_centre_m,
    palm_face_x_m,
    place_clear,
    run_grasp,
)
from gripstate.sim.mjcf import FingerParams, ModelParams, sample_finger_params
from gripstate.sim.objects import (
    ObjectInstance,
    ObjectVariation,
    get_object,
    object_names,
    sample_object,
)
from gripstate.sim.randomize import GraspWorld, RandomizationConfig, draw_world
from gripstate.sim.sensors import (
    CameraParams,
    TaxelParams,
    camera_ground_truth,
    sample_sensor_gains,
    taxel_readings,
)

__all__ = [
    "ExperimentConfig",
    "GraspPlan",
    "GraspResult",
    "plan_grasps",
    "draw_object",
    "place_object",
    "simulate_grasp",
    "SimulationError",
    "provenance",
    "simulate",
    "simulate_to",
    "hand_variations",
    "limit_violation",
]

GENERATOR = "gripstate.sim"
MAX_PLACEMENT_REDRAWS = 50
MAX_PHYSICS_REDRAWS = 5  # grasps simulated again after a physics blow-up (see the docstring)


class SimulationError(ValueError):
    """A grasp the physics could not simulate within the hand's limits, even redrawn (a
    ValueError, so the command line reports it in one line with exit status 2)."""


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything that defines a simulated dataset (saved in its metadata).

    Attributes:
        objects: object names (default: the 20 of :data:`gripstate.sim.objects.OBJECTS`).
        grasps_per_object: grasps of each object (3, as in the paper).
        fixed_objects: weld every object in place (the analytical model's assumption).
        seed: the one seed of the dataset.
        finger_variations: draw per-finger transmission variations (else all fingers nominal).
        timestep_s: physics step.
        physics: how grasps are driven and ended.
        taxel: the contact sensors.
        camera: the ground-truth camera rig.
        finger: the nominal transmission the per-finger variations are drawn around.
        object_variation: how objects are varied and placed (sizes, mass, friction, gap...).
        randomize: domain randomisation (None: one hand for the whole dataset, as above);
            when set, its object ranges replace ``object_variation`` and every grasp draws its
            own hand, sensors, motion and camera.
        episodes: ``"closing"`` (the paper's grasps: fully open to stopped) or ``"cycles"``
            (whole grasp cycles scripted by :mod:`gripstate.sim.episodes`, with a ``phase``
            column; each grasp's script is drawn from ``[seed, 3, i]``).
    """

    objects: tuple[str, ...] = field(default_factory=lambda: tuple(object_names()))
    grasps_per_object: int = 3
    fixed_objects: bool = False
    seed: int = 0
    finger_variations: bool = True
    timestep_s: float = 0.002
    physics: PhysicsParams = field(default_factory=PhysicsParams)
    taxel: TaxelParams = field(default_factory=TaxelParams)
    camera: CameraParams = field(default_factory=CameraParams)
    finger: FingerParams = field(default_factory=FingerParams)
    object_variation: ObjectVariation = field(default_factory=ObjectVariation)
    randomize: RandomizationConfig | None = None
    episodes: str = "closing"

    def __post_init__(self) -> None:
        if self.episodes not in EPISODE_KINDS:
            raise ValueError(
                f"ExperimentConfig.episodes: expected one of {EPISODE_KINDS}, got {self.episodes!r}"
            )
        if not self.objects:
            raise ValueError("ExperimentConfig.objects: expected at least one object")
        for name in self.objects:
            get_object(name)  # raises naming the unknown object
        if len(set(self.objects)) != len(self.objects):
            raise ValueError(f"ExperimentConfig.objects: duplicate names in {list(self.objects)}")
        if not isinstance(self.grasps_per_object, int) or self.grasps_per_object < 1:
            raise ValueError(
                f"ExperimentConfig.grasps_per_object: expected an integer >= 1, got "
                f"{self.grasps_per_object!r}"
            )
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"ExperimentConfig.seed: expected an integer >= 0, got {self.seed!r}")
        ModelParams(timestep_s=self.timestep_s)  # validates the timestep
        ticks = self.physics.control_period_s / self.timestep_s
        if abs(ticks - round(ticks)) > 1e-9:
            raise ValueError(
                f"ExperimentConfig: physics.control_period_s ({self.physics.control_period_s}) "
                f"must be a whole number of timesteps ({self.timestep_s})"
            )

    @property
    def n_grasps(self) -> int:
        return len(self.objects) * self.grasps_per_object

    def to_dict(self) -> dict[str, Any]:
        return {
            "objects": list(self.objects),
            "grasps_per_object": self.grasps_per_object,
            "fixed_objects": self.fixed_objects,
            "seed": self.seed,
            "finger_variations": self.finger_variations,
            "timestep_s": self.timestep_s,
            "physics": asdict(self.physics),
            "taxel": self.taxel.to_dict(),
            "camera": self.camera.to_dict(),
            "finger": self.finger.to_dict(),
            "object_variation": self.object_variation.to_dict(),
            "randomize": None if self.randomize is None else self.randomize.to_dict(),
            "episodes": self.episodes,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ExperimentConfig:
        """Inverse of :meth:`to_dict`; unknown fields are an error naming them."""
        d = dict(d)
        if "objects" in d:
            objs = d["objects"]
            if not isinstance(objs, (list, tuple)) or not all(isinstance(x, str) for x in objs):
                raise ValueError(
                    f"ExperimentConfig.objects: expected a list of object names, got {objs!r}"
                )
            d["objects"] = tuple(objs)
        if "physics" in d:
            d["physics"] = config_from_dict(PhysicsParams, d["physics"], "ExperimentConfig.physics")
        if "taxel" in d:
            d["taxel"] = TaxelParams.from_dict(d["taxel"])
        if "camera" in d:
            d["camera"] = CameraParams.from_dict(d["camera"])
        if "finger" in d:
            d["finger"] = FingerParams.from_dict(d["finger"])
        if "object_variation" in d:
            d["object_variation"] = ObjectVariation.from_dict(d["object_variation"])
        if d.get("randomize") is not None:
            d["randomize"] = RandomizationConfig.from_dict(d["randomize"])
        return config_from_dict(cls, d, "ExperimentConfig")

    @property
    def objects_varied(self) -> ObjectVariation:
        """The object variation in force (the randomisation's, if any)."""
        return self.randomize.objects if self.randomize is not None else self.object_variation


@dataclass(frozen=True)
class GraspPlan:
    """One planned grasp: its id, index, the randomised object and the world it runs in."""

    index: int
    grasp_id: str
    obj: ObjectInstance
    world: GraspWorld


def hand_variations(config: ExperimentConfig, hand: Hand) -> tuple[ModelParams, np.ndarray]:
    """The simulated hand's own parameters: per-finger transmission and (F, S) sensor gains."""
    rng = np.random.default_rng([config.seed, 0])
    fingers = (
        sample_finger_params(hand, rng, config.finger)
        if config.finger_variations
        else tuple(config.finger for _ in hand.fingers)
    )
    gains = sample_sensor_gains((hand.n_fingers, hand.n_sensors), config.taxel, rng)
    return ModelParams(timestep_s=config.timestep_s, fingers=fingers), gains


def draw_object(
    config: ExperimentConfig,
    hand: Hand,
    name: str,
    index: int,
    attempt: int = 0,
    redraw: int = 0,
) -> ObjectInstance:
    """Grasp ``index``'s object, drawn from ``[seed, 1, index]``.

    Redraw ``attempt`` = k > 0 (a placement that could not be made) uses ``[seed, 1, index, k]``;
    ``redraw`` = r > 0 (the grasp is simulated again after a physics blow-up) uses
    ``[seed, 4, index, r]``, and ``[seed, 4, index, r, k]`` for its placement redraws.
    """
    if redraw:
        key = [config.seed, 4, index, redraw] + ([attempt] if attempt else [])
    else:
        key = [config.seed, 1, index] if attempt == 0 else [config.seed, 1, index, attempt]
    return sample_object(
        get_object(name),
        np.random.default_rng(key),
        palm_face_x_m(),
        closing_axis_centre_m(hand),
        config.physics.hand_height_m,
        variation=config.objects_varied,
    )


def plan_grasps(config: ExperimentConfig, hand: Hand = ROBOTIQ_3F) -> list[GraspPlan]:
    """Every grasp of the experiment, objects in order, repetitions inside."""
    mp, gains = hand_variations(config, hand)
    shared = GraspWorld(
        mp, gains, config.taxel, config.physics, config.camera, config.fixed_objects
    )
    out = []
    for oi, name in enumerate(config.objects):
        for rep in range(config.grasps_per_object):
            i = oi * config.grasps_per_object + rep
            world = shared
            if config.randomize is not None:
                world = draw_world(
                    config.randomize,
                    hand,
                    config.finger,
                    config.taxel,
                    config.physics,
                    config.camera,
                    config.timestep_s,
                    np.random.default_rng([config.seed, 3, i]),
                )
                if config.fixed_objects:
                    world = replace(world, fixed=True)
            out.append(GraspPlan(i, f"{name}-{rep + 1}", draw_object(config, hand, name, i), world))
    return out


@dataclass
class GraspResult:
    """One simulated grasp: its plan index, arrays (t, g, c, q) and provenance record."""

    index: int
    arrays: dict[str, np.ndarray]
    info: dict[str, Any]


def place_object(
    config: ExperimentConfig, hand: Hand, plan: GraspPlan, redraw: int = 0
) -> tuple[ObjectInstance, Any, int]:
    """Place the plan's object clear of the open hand, redrawing it if it cannot be.

    ``redraw`` > 0: the object of the grasp's r-th physics redraw (:func:`draw_object`).
    Returns the placed object, its compiled scene and the number of redraws. Raises
    ``PlacementError`` naming the object after ``MAX_PLACEMENT_REDRAWS`` redraws.
    """
    w, obj = plan.world, plan.obj
    for attempt in range(MAX_PLACEMENT_REDRAWS + 1):
        if attempt or redraw:
            obj = draw_object(config, hand, plan.obj.name, plan.index, attempt, redraw)
        try:
            placed, model = place_clear(hand, w.mp, obj, w.fixed, w.physics.hand_height_m)
            return placed, model, attempt
        except PlacementError:
            continue
    raise PlacementError(
        f"grasp {plan.grasp_id}: object {plan.obj.name} cannot be placed clear of the open "
        f"hand in {MAX_PLACEMENT_REDRAWS + 1} draws; narrow its size or yaw range"
    )


def limit_violation(hand: Hand, q: np.ndarray) -> tuple[int, str] | None:
    """The first joint whose ``q (T, F, J)`` rad leaves its limits by more than the dataset
    format's margin (``JOINT_LIMIT_MARGIN_RAD``): ``(sample, "B1 = -0.216 rad")``, or None.
    Such a sample is a contact blow-up of the physics (the object pushed through a finger for
    a frame), not a pose of the hand."""
    m = JOINT_LIMIT_MARGIN_RAD
    lo, hi = np.array(hand.lower_rad()) - m, np.array(hand.upper_rad()) + m  # (F, J)
    bad = (q < lo) | (q > hi)  # (T, F, J); NaN (no truth) compares False: never a violation
    if not bad.any():
        return None
    fi, ji = np.argwhere(bad.any(axis=0))[0]  # the first finger, then joint, in hand order
    t = int(np.flatnonzero(bad[:, fi, ji])[0])
    finger = hand.fingers[fi]
    return t, f"{finger.name}{finger.joints[ji].name} = {q[t, fi, ji]:.3f} rad"


def _outside_limits(hand: Hand, q: np.ndarray) -> str | None:
    """:func:`limit_violation` as ``"B1 = -0.216 rad at sample 64"``."""
    bad = limit_violation(hand, q)
    return None if bad is None else f"{bad[1]} at sample {bad[0]}"


def simulate_grasp(config: ExperimentConfig, hand: Hand, plan: GraspPlan) -> GraspResult:
    """Simulate one planned grasp (pure: the same plan gives the same result anywhere).

    A grasp whose recorded joint angles leave the hand's limits beyond the dataset format's
    margin (a contact blow-up: one frame of the object pushed through a finger) is simulated
    again with a redrawn object, up to ``MAX_PHYSICS_REDRAWS`` times; its record counts the
    redraws and names the first failure. Raises ``SimulationError`` after that.
    """
    w = plan.world
    failures: list[str] = []
    for redraw in range(MAX_PHYSICS_REDRAWS + 1):
        obj, model, redraws = place_object(config, hand, plan, redraw)
        if config.episodes == "cycles":  # whole grasp cycles (issue 12); closing is unchanged
            from gripstate.sim.episodes import plan_episode, run_episode

            script = plan_episode(
                np.random.default_rng([config.seed, 3, plan.index]),
                hand,
                w.physics,
                free_object=not w.fixed,
            )
            rec = run_episode(hand, w.mp, w.physics, obj, script, fixed=w.fixed, model=model)
        else:
            rec = run_grasp(hand, w.mp, w.physics, obj, fixed=w.fixed, model=model)
        rng = np.random.default_rng([config.seed, 2, plan.index])
        c = taxel_readings(rec.force, w.gains, w.taxel, rng)
        q, cam = camera_ground_truth(rec.truth_t, rec.truth_q, rec.t, w.camera, rng)
        bad = _outside_limits(hand, q)
        if bad is None:
            break
        failures.append(bad)
    else:
        raise SimulationError(
            f"grasp {plan.grasp_id}: the joint angles left the hand's limits in "
            f"{MAX_PHYSICS_REDRAWS + 1} simulations with redrawn objects (first: {failures[0]})"
        )
    info = {
        "grasp": plan.grasp_id,
        "object": obj.to_dict(),
        **rec.summary(),
        "camera": cam,
        "physics_steps": rec.steps,
    }
    if redraws:
        info["placement_redraws"] = redraws
    if failures:
        info["physics_redraws"] = len(failures)
        info["physics_failure"] = failures[0]
    if w.randomized:
        info["world"] = w.record()
    arrays = {"t": rec.t, "g": rec.g, "c": c, "q": q}
    if getattr(rec, "phase", None) is not None:
        arrays["phase"] = rec.phase
    return GraspResult(plan.index, arrays, info)


def _frame(hand: Hand, plan: GraspPlan, arrays: dict[str, np.ndarray]) -> pd.DataFrame:
    t = arrays["t"]
    n = t.size
    cols: dict[str, Any] = {GRASP: [plan.grasp_id] * n, OBJECT: [plan.obj.name] * n, TIME: t}
    for fi, finger in enumerate(hand.fingers):
        cols[hand.g_column(finger.name)] = arrays["g"][:, fi]
    for fi, finger in enumerate(hand.fingers):
        for si, s in enumerate(finger.sensors):
            cols[hand.c_column(finger.name, s)] = arrays["c"][:, fi, si]
    for fi, finger in enumerate(hand.fingers):
        for ji, j in enumerate(finger.joints):
            cols[hand.q_column(finger.name, j.name)] = arrays["q"][:, fi, ji]
    if "phase" in arrays:
        cols[PHASE] = arrays["phase"].astype(str)
    return pd.DataFrame(cols)


def _progress(enabled: bool):  # noqa: ANN202 - rich types stay local
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from gripstate.console import console

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=not enabled,
        transient=False,
    )


def provenance(
    config: ExperimentConfig,
    hand: Hand,
    infos: list[dict[str, Any]],
    complete: bool = True,
) -> dict[str, Any]:
    """The dataset's provenance from the grasps simulated so far (``infos``, in plan order)."""
    import mujoco

    from gripstate.provenance import versions

    mp, gains = hand_variations(config, hand)
    moved = [i["object_moved_mm"] > 3.0 or i["object_turned_deg"] > 3.0 for i in infos]
    model: dict[str, Any] = {
        "mujoco_version": mujoco.__version__,
        **mp.to_dict(),
        "sensor_gains": np.round(gains, 6).tolist(),
    }
    if config.randomize is not None:
        model["note"] = (
            f"randomised ({config.randomize.name}): each grasp's own fingers, sensor law, gains, "
            "motion and camera are in grasps[i].world; the above is the unused base draw"
        )
    return {
        "generator": GENERATOR,
        "seed": config.seed,
        "config": config.to_dict(),
        "status": "complete" if complete else "partial",
        "planned_grasps": config.n_grasps,
        "model": model,
        "grasps": infos,
        "summary": {
            "grasps": len(infos),
            "rows": int(sum(i["rows"] for i in infos)),
            "objects_moved_fraction": float(np.mean(moved)) if infos else 0.0,
            "mujoco_warnings": int(sum(i["mujoco_warnings"] for i in infos)),
            "placement_redraws": int(sum(i.get("placement_redraws", 0) for i in infos)),
            "physics_redraws": int(sum(i.get("physics_redraws", 0) for i in infos)),
        },
        "versions": versions(("gripstate", "numpy", "pandas", "pyarrow", "mujoco")),
    }


def dataset_metadata(config: ExperimentConfig, hand: Hand, prov: dict[str, Any]) -> DatasetMetadata:
    return DatasetMetadata(
        hand=hand,
        sensor_rate_hz=config.physics.sensor_rate_hz,
        ground_truth_rate_hz=config.camera.rate_hz,
        provenance=prov,
    )


def grasp_frame(hand: Hand, plan: GraspPlan, result: GraspResult) -> pd.DataFrame:
    """The dataset rows of one simulated grasp."""
    return _frame(hand, plan, result.arrays)


def simulate(
    config: ExperimentConfig,
    workers: int = 1,
    progress: bool = True,
    hand: Hand = ROBOTIQ_3F,
    executor: str = "local",
    address: str | None = None,
) -> Dataset:
    """Simulate the experiment and return it as a dataset (in memory).

    Args:
        config: what to simulate (see :class:`ExperimentConfig`).
        workers: worker processes (1 = in this process), or the CPUs of a local Ray. The data
            does not depend on it.
        progress: show a progress bar (rich, on stderr).
        hand: the hand to simulate; its description generates the model and the columns.
        executor: ``"local"`` (processes on this machine) or ``"ray"`` (Ray tasks).
        address: Ray cluster address (executor ``"ray"``; None starts a local Ray).
    Returns:
        the dataset: rows at ``config.physics.sensor_rate_hz``, grasps in plan order.
    """
    from gripstate.sim.executors import check_executor, run_grasps

    check_executor(executor, workers, address)
    plans = plan_grasps(config, hand)
    results: list[GraspResult | None] = [None] * len(plans)
    with _progress(progress) as bar:
        task = bar.add_task("simulating grasps", total=len(plans))
        for r in run_grasps(config, hand, plans, executor, workers, address):
            results[r.index] = r
            bar.advance(task)
    done = [r for r in results if r is not None]
    frame = pd.concat(
        [_frame(hand, p, r.arrays) for p, r in zip(plans, done, strict=True)], ignore_index=True
    )
    prov = provenance(config, hand, [r.info for r in done])
    return Dataset(frame, dataset_metadata(config, hand, prov), source="<simulated>")


def simulate_to(
    config: ExperimentConfig,
    out: str | os.PathLike[str],
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
    hand: Hand = ROBOTIQ_3F,
    resume: bool = False,
    executor: str = "local",
    address: str | None = None,
    part_grasps: int = 100,
) -> Path:
    """Simulate and write the dataset to ``out`` (a folder, or a .parquet/.csv file).

    A folder is written as it goes (:func:`gripstate.sim.corpus.write_corpus`: Parquet parts of
    ``part_grasps`` grasps, metadata updated atomically, every finished grasp kept on disk at
    once) and ``resume=True`` continues an interrupted one. A single file is simulated in
    memory and written atomically at the end. Refuses before simulating if ``out`` exists and
    neither ``overwrite`` nor ``resume`` is given, and ``overwrite`` replaces only a dataset the
    simulator wrote (:func:`gripstate.dataset.io.check_replaceable`).
    """
    from gripstate.dataset.schema import DatasetError
    from gripstate.sim.corpus import write_corpus

    out = Path(out)
    if overwrite and not resume:
        check_replaceable(out, GENERATOR)  # reads only; refuses anything simulate did not write
    if out.suffix in (".parquet", ".csv"):
        if resume:
            raise DatasetError(f"{out}: --resume needs a dataset folder, not a single file")
        if out.exists() and not overwrite:
            raise DatasetError(f"{out}: already exists (pass overwrite=True / --overwrite)")
        ds = simulate(config, workers, progress, hand, executor, address)
        return write_dataset(ds.frame, out, ds.metadata, overwrite=overwrite)
    return write_corpus(
        config,
        out,
        workers=workers,
        overwrite=overwrite,
        resume=resume,
        progress=progress,
        hand=hand,
        executor=executor,
        address=address,
        part_grasps=part_grasps,
    )
