"""MCAP samples of Task-B rollouts (for people, in Foxglove).

:class:`FixtureRecorder` is the ``on_substep`` callback of a
:class:`~stages.primitives.task_b_env.FixtureEnv`: every ``every`` simulation steps it writes one
frame with :class:`stages.sim.mcap.writer.EpisodeWriter`: the bodies on ``/tf``, the contacts
on the fixture with their normal forces on ``/contacts``, and the fixture joint's coordinate and
the skill's progress on ``/fixture/state``. (Task-A rollouts use the held-state recorder,
:class:`stages.held.recording.EpisodeRecorder`: the object's contacts, finger forces and
displacement.)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import mujoco

from stages.sim.mcap.contacts import contacts_from_data
from stages.sim.mcap.writer import EpisodeWriter
from stages.sim.scene import Scene

__all__ = ["FixtureRecorder"]


class FixtureRecorder:
    """Writes every ``every``-th simulation step of a Task-B episode to an MCAP file.

    Args:
        path: the ``.mcap`` file (written atomically by the episode writer).
        scene: the scene the episode runs in (with its fixture bodies).
        state: returns the fixture's (joint coordinate, progress) now.
        metadata: string key/values of the episode.
        every: steps per recorded frame (>= 1).
    """

    def __init__(
        self,
        path: Path,
        scene: Scene,
        state: Callable[[], tuple[float, float]],
        metadata: Mapping[str, str],
        every: int = 10,
    ):
        if every < 1:
            raise ValueError(f"every must be >= 1 step, got {every}")
        self.scene, self.state, self.every = scene, state, int(every)
        self.bodies = [int(b) for b in scene.fixture_body_ids]
        self.writer = EpisodeWriter(path, scene.model, metadata=dict(metadata), overwrite=True)
        self.steps = 0

    def __enter__(self) -> FixtureRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.writer.close(discard=exc_type is not None)

    def update_metadata(self, metadata: Mapping[str, str]) -> None:
        """Adds key/values (e.g. the outcome) to the episode metadata."""
        self.writer.update_metadata(dict(metadata))

    def __call__(self, data: mujoco.MjData) -> None:
        self.steps += 1
        if self.steps % self.every:
            return
        q, progress = self.state()
        self.writer.write_frame(
            self.steps * self.scene.model.opt.timestep,
            data,
            contacts=contacts_from_data(self.scene.model, data, self.bodies),
            numeric={"/fixture/state": {"q": float(q), "progress": float(progress)}},
        )
