"""Fixture MJCF files (articulated Task-B fixtures such as doors and switches, issue 27):
loading them as MjSpecs and attaching them to the tabletop scene.

A fixture MJCF has one fixed-base root body ``base`` in its worldbody (no joint on it); its
frame's origin is where the fixture stands on the table. :func:`attach_fixtures` attaches each
fixture under the prefix :func:`fixture_prefix` at a world pose, so the root body of fixture
``k`` is ``fixture_prefix(k) + "base"``; its pose can be moved between episodes by writing
``model.body_pos``/``model.body_quat`` of that body and calling ``mj_forward``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from stages.sim.object_mjcf import SceneError, load_mjcf_spec

__all__ = ["FIXTURE_ROOT", "attach_fixtures", "fixture_prefix", "load_fixture_spec"]

FIXTURE_ROOT = "base"
"""Name of a fixture's fixed root body inside its MJCF."""


def fixture_prefix(k: int) -> str:
    """Name prefix of the ``k``-th attached fixture: ``fixture/``, then ``fixture1/``, ..."""
    return "fixture/" if k == 0 else f"fixture{k}/"


def load_fixture_spec(path: Path) -> mujoco.MjSpec:
    """A fixture MJCF as an MjSpec, mesh paths made absolute.

    Raises:
        SceneError: the file is missing, does not parse, or has no fixed root body ``base``.
    """
    spec = load_mjcf_spec(path, "fixture")
    root = spec.body(FIXTURE_ROOT)
    if root is None or root.parent.name != "world" or root.first_joint() is not None:
        raise SceneError(
            f"fixture MJCF {str(path)!r} needs a fixed root body {FIXTURE_ROOT!r} in its worldbody"
        )
    return spec


def attach_fixtures(scene: mujoco.MjSpec, fixtures: Sequence[tuple[Path, Sequence[float]]]) -> None:
    """Attach fixtures to the scene's worldbody.

    Args:
        scene: the scene spec.
        fixtures: (fixture MJCF path, world pose (x, y, z, qw, qx, qy, qz) of its root body)
            pairs; a 3-vector pose means an unrotated fixture.

    Raises:
        SceneError: a bad file or pose.
    """
    for k, (path, pose) in enumerate(fixtures):
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape not in ((3,), (7,)) or not np.all(np.isfinite(pose)):
            raise SceneError(f"fixture pose must be (x, y, z[, qw, qx, qy, qz]), got {pose}")
        quat = pose[3:] / np.linalg.norm(pose[3:]) if len(pose) == 7 else np.array([1.0, 0, 0, 0])
        frame = scene.worldbody.add_frame(pos=pose[:3].tolist(), quat=quat.tolist())
        scene.attach(load_fixture_spec(Path(path)), frame=frame, prefix=fixture_prefix(k))
