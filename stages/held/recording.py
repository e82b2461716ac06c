"""MCAP samples of held-state disturbance tests and release trials (for people, in Foxglove).

:class:`EpisodeRecorder` is an ``on_step`` callback for
:func:`stages.held_states.simulate.disturbance_test` and :func:`stages.release.trials.run_trial`:
every ``every`` simulation steps it writes one frame with :class:`stages.sim.mcap.writer.
EpisodeWriter`: the bodies on ``/tf``, the object's contacts with their normal forces on
``/contacts`` (:func:`stages.sim.mcap.contacts.contacts_from_data`), the normal force of each
finger on the object on ``/fingers/force`` [N] and the object's displacement from its pose at
the start of the recording on ``/object/displacement`` (translation [m], rotation [deg]).
Message times are the recorder's own clock (steps x timestep), so an episode made of several
restored runs (the six disturbance pushes) still has increasing times.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np

from stages.held.fingers import FingerMap, finger_forces, object_pose, rotation_angle
from stages.sim.mcap.contacts import contacts_from_data
from stages.sim.mcap.writer import EpisodeWriter
from stages.sim.scene import Scene

__all__ = ["MCAP_DIR", "EpisodeRecorder", "RecorderError"]

MCAP_DIR = "mcap"
"""Folder of a shard that holds the sample MCAP files."""


class RecorderError(ValueError):
    """A bad recorder argument."""


class EpisodeRecorder:
    """Writes every ``every``-th simulation step of one episode to an MCAP file.

    Args:
        path: the ``.mcap`` file (written atomically by the episode writer).
        scene: the scene the episode runs in.
        fmap: its finger map.
        metadata: string key/values of the episode (skill, mask, outcome, ...).
        every: steps per recorded frame (>= 1).

    Use as a context manager; pass the instance as ``on_step``.
    """

    def __init__(
        self,
        path: Path,
        scene: Scene,
        fmap: FingerMap,
        metadata: Mapping[str, str],
        every: int = 10,
    ):
        if every < 1:
            raise RecorderError(f"every must be >= 1 step, got {every}")
        self.scene, self.fmap, self.every = scene, fmap, int(every)
        self.names = [f.name for f in scene.hand.fingers]
        self.writer = EpisodeWriter(path, scene.model, metadata=dict(metadata), overwrite=True)
        self.steps = 0
        self.start: np.ndarray | None = None

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.writer.close(discard=exc_type is not None)

    def update_metadata(self, metadata: Mapping[str, str]) -> None:
        """Adds key/values (e.g. the outcome) to the episode metadata."""
        self.writer.update_metadata(dict(metadata))

    def __call__(self, data: mujoco.MjData) -> None:
        self.steps += 1
        if self.start is None:
            self.start = object_pose(self.scene, data)
        if self.steps % self.every:
            return
        pose = object_pose(self.scene, data)
        forces = finger_forces(self.scene, data, self.fmap)
        body = self.scene.object_body_id
        self.writer.write_frame(
            self.steps * self.scene.model.opt.timestep,
            data,
            contacts=contacts_from_data(self.scene.model, data, [body]),
            numeric={
                "/fingers/force": {n: float(f) for n, f in zip(self.names, forces, strict=True)},
                "/object/displacement": {
                    "translation": float(np.linalg.norm(pose[:3] - self.start[:3])),
                    "rotation_deg": float(np.rad2deg(rotation_angle(self.start[3:], pose[3:]))),
                },
            },
        )
