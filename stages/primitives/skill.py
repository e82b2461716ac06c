"""The contract every primitive skill meets: environment, scripted expert, frozen base policy.

A **skill environment** (:class:`SkillEnv`) owns one MuJoCo scene (the hand, and the skill's
object or fixture), randomizes it per episode from a ``numpy`` generator, takes the hand's
joint-space action ``(p, r, q)`` (:meth:`stages.sim.scene.Scene.set_action`; 28-D for
dexforge's hand) once per control step, and reports the skill's observation (joint states plus
task-specific geometric features), a dense progress measure, success, and a failure reason.

A **scripted expert** (:class:`Expert`) is privileged: it reads the environment's true geometry
(object and fixture poses) to produce actions. Demonstrations come from experts with noise
injected into the executed action (DART-style) while the expert's clean action is recorded.

A **base policy** (:class:`BasePolicy`) is the frozen, learned controller composition uses as a
black box: ``act(obs_history) -> action`` on the last ``history`` observations.

Task-A environments live in :mod:`stages.primitives.task_a`, Task-B ones in
:mod:`stages.primitives.task_b`; :mod:`stages.primitives.registry` gathers both.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Literal

import mujoco
import numpy as np

from stages.sim.scene import Scene

__all__ = ["BasePolicy", "Expert", "SkillEnv", "SkillError"]


class SkillError(ValueError):
    """A bad skill request: unknown skill name, fixture out of reach, corrupt checkpoint, ..."""


class SkillEnv(ABC):
    """One primitive skill's world.

    Attributes:
        name: skill name (``"GraspBall"``, ..., ``"OpenDoor"``, ...).
        task: ``"A"`` (retention: grasp and hold an object) or ``"B"`` (interaction with a
            fixture).
        scene: the compiled scene (its ``model``); ``data`` is this environment's state.
        control_dt: seconds per control step (one action).
        max_steps: control steps before an episode times out.
    """

    name: str
    task: Literal["A", "B"]
    scene: Scene
    data: mujoco.MjData
    control_dt: float
    max_steps: int

    @property
    def action_dim(self) -> int:
        """Length of the hand's joint-space action ``(p, r, q)``."""
        return int(self.scene.hand.n_action)

    @property
    @abstractmethod
    def obs_dim(self) -> int:
        """Length of one observation."""

    @abstractmethod
    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """Start an episode with a pose/parameters drawn from ``rng``; return the first
        observation.  # (obs_dim,)"""

    @abstractmethod
    def step(self, action: np.ndarray) -> np.ndarray:
        """Apply one action for ``control_dt`` and return the next observation.  # (obs_dim,)"""

    @abstractmethod
    def observation(self) -> np.ndarray:
        """The current observation: joint states and the skill's geometric features.
        # (obs_dim,)"""

    @abstractmethod
    def progress(self) -> float:
        """Dense progress in [0, 1] (door angle over its goal, button travel, lift height, ...)."""

    @abstractmethod
    def success(self) -> bool:
        """The skill's success test on the current state."""

    @abstractmethod
    def recorder(self, path, metadata):
        """An MCAP recorder of this environment's episodes: a context manager that is also the
        ``on_substep`` callback (called with ``data`` after every simulation step), with
        ``update_metadata(mapping)``."""

    @abstractmethod
    def failure_reason(self) -> str:
        """Why the current state is not a success (``""`` when it is), one short token such as
        ``"dropped"`` or ``"door_closed"``."""


class Expert(ABC):
    """A privileged scripted controller for one skill."""

    @abstractmethod
    def reset(self, env: SkillEnv) -> None:
        """Plan for the episode ``env`` has just been reset to."""

    @abstractmethod
    def act(self, env: SkillEnv) -> np.ndarray:
        """The clean expert action for the current step.  # (action_dim,)"""

    @classmethod
    def can_lock(cls, fingers: frozenset[str]) -> bool:
        """Whether the expert still does its skill with ``fingers`` locked curled
        (:mod:`stages.primitives.locking`); none by default."""
        return False


class BasePolicy(ABC):
    """A frozen primitive policy.

    Attributes:
        skill: the skill it was trained for.
        history: how many past observations :meth:`act` reads (the seed: 2).
    """

    skill: str
    history: int

    @abstractmethod
    def reset(self) -> None:
        """Forget any internal state (noise stream, action chunk) before an episode."""

    @abstractmethod
    def act(self, obs_history: np.ndarray) -> np.ndarray:
        """The action to execute now, from the last ``history`` observations, oldest first.

        Args:
            obs_history: observations.  # (history, obs_dim)

        Returns:
            The action to execute now (a policy may execute several actions of one predicted
            chunk before it predicts again).  # (action_dim,)
        """
