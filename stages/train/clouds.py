"""The object point clouds the contact-building policy sees: observed ones, as evaluated.

Evaluation gives the policy an *observed* cloud (:func:`observed_cloud`: points drawn by area
on the object's visual mesh, with a depth camera's Gaussian noise). Training on the collision
hulls' vertices (:func:`~stages.sim.surface.object_points`, one fixed cloud per object) showed
the policy a different input than it is evaluated on; :class:`CloudSource` draws training
clouds the evaluated way instead, a fresh one per sample from the ``contact.cloud`` seed
stream (``train.contact.cloud``), the k-th cloud drawn from draw k of the stream (the
callers draw in a fixed order, so the clouds are a pure function of the inputs and the seed).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from stages.sim.surface import object_points
from stages.train.config import CLOUD_KINDS
from stages.train.streams import stream_rng

__all__ = ["CLOUD_KINDS", "CloudError", "CloudSource", "observed_cloud"]


class CloudError(ValueError):
    """An object whose cloud cannot be drawn."""


def _mesh(visual_obj: Path) -> trimesh.Trimesh:
    mesh = trimesh.load(str(visual_obj), force="mesh", process=False)
    if len(mesh.faces) == 0 or mesh.area <= 0:
        raise CloudError(f"visual mesh {str(visual_obj)!r} has no surface to sample")
    return mesh


def _observed(
    mesh: trimesh.Trimesh,
    n_points: int,
    rest_pose: np.ndarray,
    table_height: float,
    noise: float,
    rng: np.random.Generator,
) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(mesh, n_points, seed=rng)
    pts = np.asarray(pts, dtype=np.float64)
    if noise > 0:
        pts = pts + rng.normal(0.0, noise, pts.shape)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(rest_pose[3:], dtype=np.float64))
    world = pts @ rot.reshape(3, 3).T + np.asarray(rest_pose[:3], dtype=np.float64)
    return (world - np.array([0.0, 0.0, table_height])).astype(np.float32)


def observed_cloud(
    visual_obj: Path,
    n_points: int,
    rest_pose: np.ndarray,
    table_height: float,
    noise: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """An observed point cloud of the object at ``rest_pose``, table frame [m].  # (P, 3)

    ``n_points`` points drawn uniformly (by area) on the *visual* mesh's surface, never the
    collision hulls' vertices the privileged steps use, each displaced by isotropic Gaussian
    noise of ``noise`` [m] per coordinate (a depth camera's), from ``rng``.

    Raises:
        CloudError: a mesh without surface.
    """
    return _observed(_mesh(visual_obj), n_points, rest_pose, table_height, noise, rng)


class CloudSource:
    """Training clouds of the contact policy: ``kind`` ``hull`` (the fixed hull-vertex cloud
    of each object and pose, as before) or ``observed`` (:func:`observed_cloud`; the k-th
    call draws from draw k of the ``contact.cloud`` stream under ``seed``).

    Args:
        objects: object id -> decompose object directory (object.xml, visual.obj).
        n_points: points per cloud.
        table_height: table top height [m].
        kind: one of :data:`CLOUD_KINDS`.
        noise: observed clouds' Gaussian noise per coordinate [m].
        seed: base seed of the ``contact.cloud`` stream.
    """

    def __init__(
        self,
        objects: Mapping[str, Path],
        n_points: int,
        table_height: float,
        kind: str = "hull",
        noise: float = 0.0,
        seed: int = 0,
    ) -> None:
        if kind not in CLOUD_KINDS:
            raise CloudError(f"unknown cloud kind {kind!r}; valid: {list(CLOUD_KINDS)}")
        if noise < 0:
            raise CloudError(f"cloud noise must be >= 0 [m], got {noise}")
        self.objects, self.n_points, self.height = objects, n_points, table_height
        self.kind, self.noise, self.seed = kind, noise, seed
        self._meshes: dict[str, trimesh.Trimesh] = {}
        self._hulls: dict[tuple, np.ndarray] = {}
        self.drawn = 0  # observed clouds drawn so far (the next one's stream draw)

    def __call__(self, object_id: str, pose: np.ndarray) -> np.ndarray:
        """A cloud of ``object_id`` at ``pose`` (position, quaternion w x y z), table frame
        [m]: the object's hull cloud, or the next observed one.  # (P, 3)"""
        if object_id not in self.objects:
            raise CloudError(f"object {object_id!r} is not in the decompose artifact")
        pose = np.asarray(pose, dtype=np.float64)
        if self.kind == "hull":
            key = (object_id, *np.round(pose, 9))
            if key not in self._hulls:
                xml = self.objects[object_id] / "object.xml"
                self._hulls[key] = object_points(xml, self.n_points, pose, self.height)
            return self._hulls[key]
        if object_id not in self._meshes:
            self._meshes[object_id] = _mesh(self.objects[object_id] / "visual.obj")
        rng = stream_rng(self.seed, "contact.cloud", self.drawn)
        self.drawn += 1
        return _observed(self._meshes[object_id], self.n_points, pose, self.height, self.noise, rng)
