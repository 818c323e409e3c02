"""Helpers of the simulator tests (imported as a module: the test folders have no packages)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from gripstate.hand import Hand
from gripstate.sim.grasp import Handles, PhysicsParams, build_model, initial_pose
from gripstate.sim.mjcf import ModelParams, names
from gripstate.sim.objects import ObjectInstance, Part


def fh_reference_deg(g: np.ndarray) -> np.ndarray:
    """The quasistatic F&H free-closing curve (the issue's numbers), (T,) counts -> (T, 3) deg.

    g <= 110: th1 = 0.5 g, th2 = 0, th3 = -0.5 g; 110..140: th3 = -55; 140..240: th1 = 70,
    th2 = 0.9 (g - 140); nothing moves beyond 240.
    """
    g = np.minimum(np.asarray(g, dtype=float), 240.0)
    th1 = np.minimum(0.5 * g, 70.0)
    th2 = np.clip(0.9 * (g - 140.0), 0.0, 90.0)
    th3 = np.maximum(-0.5 * g, -55.0)
    return np.stack([th1, th2, th3], axis=-1)


def post_in_front_of(
    hand: Hand, finger: int, phalanx: int, g_block: float, radius_m: float = 0.005
) -> ObjectInstance:
    """A short fixed post that the given phalanx meets near motor position ``g_block``.

    Found by forward kinematics: the pad's touch site at the free-closing pose of ``g_block``,
    moved out along the pad normal by the pad and post thickness. The post is 30 mm tall,
    centred on the finger's plane, so the other fingers (37 mm above and below) pass it.
    """
    model = build_model(hand, ModelParams(), None, False, PhysicsParams().hand_height_m)
    data = mujoco.MjData(model)
    data.qpos[Handles.resolve(model, hand).qpos_adr] = initial_pose(hand, g_block)
    # phase-1 pose of the reference curve: joint 3 counter-rotates with joint 1
    mujoco.mj_forward(model, data)
    f = hand.fingers[finger]
    site = model.site(names.touch(f.name, f.sensors[phalanx]))
    centre = data.site_xpos[site.id]
    normal = data.site_xmat[site.id].reshape(3, 3)[:, 0]  # site x = pad normal (closing side)
    p = centre + normal * (0.009 + radius_m)
    part = Part("cylinder", (radius_m, 0.015), (0.0, 0.0, 0.0))
    return ObjectInstance(
        "post",
        "test",
        False,
        1.0,
        0.1,
        0.8,
        0.5,
        0.004,
        (float(p[0]), float(p[1])),
        0.0,
        (part,),
        plinth_m=float(p[2]),
    )


def deg(x: np.ndarray) -> np.ndarray:
    return np.asarray(x) * 180.0 / math.pi
