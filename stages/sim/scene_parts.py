"""Parts of the tabletop scene that :func:`stages.sim.scene.build_scene` adds: the hand's mount,
the table (with a light and the floor) and the goal marker."""

from __future__ import annotations

import mujoco
import numpy as np

from stages.sim.hand_mount import strip_chain
from stages.sim.hand_spec import HandSpec
from stages.sim.object_mjcf import SceneError
from stages.sim.wrist_mount import WristGains, add_wrist_mount

__all__ = ["add_goal_marker", "add_table", "check_clear_at_reset", "mount_hand", "quat_mul"]

# palm down, fingers along +x: hand x -> world y, hand y -> world z, hand z -> world x
_PALM_DOWN_QUAT = (0.5, 0.5, 0.5, 0.5)
_PALM_DOWN = np.array(_PALM_DOWN_QUAT)


def mount_hand(
    scene: mujoco.MjSpec, hand: HandSpec, gravcomp: bool, hand_pos: tuple, gains: WristGains
) -> None:
    """Gravity compensation of the hand's bodies (``gravcomp``), and the hand placed
    at ``hand_pos`` [m]: by its own wrist's root body, or on an added wrist mount."""
    if gravcomp:
        for body in scene.bodies:
            if body.name != "world":
                body.gravcomp = 1.0
    if hand.has_wrist:
        root = scene.body(hand.root_body)
        root.pos = (np.asarray(root.pos) + np.asarray(hand_pos)).tolist()
    else:
        strip_chain(scene, hand.mount_strip)  # mount.body: the bodies above it carry nothing
        # mount.pos and mount.quat are in the mounted wrist frame (palm down at zero action)
        quat = quat_mul(_PALM_DOWN_QUAT, hand.mount_quat)
        pos = np.zeros(3)
        mujoco.mju_rotVecQuat(pos, np.asarray(hand.mount_pos, dtype=np.float64), _PALM_DOWN)
        add_wrist_mount(scene, hand.root_body, hand_pos, pos, quat, gains)


def quat_mul(a, b) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return out


def add_table(world: mujoco.MjsBody, table) -> None:
    """A light, the floor and the table (its top at ``table.height``) in the world body.

    Args:
        world: the scene's world body.
        table: the table (a :class:`stages.sim.scene.TableParams`).
    """
    top = table.height
    world.add_light(name="key", pos=[0, -0.5, top + 1.2], dir=[0, 0.4, -1])
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[2, 2, 0.05],
        rgba=[0.8, 0.8, 0.8, 1],
        contype=1,
        conaffinity=1,
    )
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[table.size[0] / 2, table.size[1] / 2, top / 2],
        pos=[0, 0, top / 2],
        friction=list(table.friction),
        priority=1,
        rgba=[0.55, 0.42, 0.3, 1],
        contype=1,
        conaffinity=1,
    )


def add_goal_marker(world: mujoco.MjsBody, top: float) -> None:
    """The mocap goal marker (visual only, collides with nothing) above the table top [m]."""
    body = world.add_body(name="goal", mocap=True, pos=[0, 0, top + 0.05])
    body.add_geom(
        name="goal_marker",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.01, 0, 0],
        rgba=[0.1, 0.8, 0.2, 0.4],
        contype=0,
        conaffinity=0,
        group=2,
        density=0,
    )


def check_clear_at_reset(scene) -> None:
    """Raise when the reset hand (open pose, zero wrist action) touches itself, the table or
    the floor: a mount that puts the palm into the table, or an open pose that self-collides.

    Args:
        scene: the compiled :class:`stages.sim.scene.Scene` (contacts with its object are
            allowed: a tall object may reach the hand).

    Raises:
        SceneError: naming the deepest contact and the spec keys to check.
    """
    model, data = scene.model, mujoco.MjData(scene.model)
    scene.reset(data)
    hits = []
    for c in data.contact[: data.ncon]:
        bodies = model.geom_bodyid[[c.geom1, c.geom2]]
        if c.dist <= 0 and scene.object_body_id not in bodies:
            hits.append((float(c.dist), int(c.geom1), int(c.geom2)))
    if hits:
        dist, g1, g2 = min(hits)
        name = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}" for g in (g1, g2)
        ]
        raise SceneError(
            f"hand {scene.hand.name!r} touches something at reset ({len(hits)} contacts, deepest "
            f"{name[0]!r}-{name[1]!r} {-dist * 1e3:.1f} mm): check the spec's mount.pos and "
            "mount.quat (in the mounted wrist frame) and poses.open"
        )
