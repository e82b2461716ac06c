"""MCAP samples of composite rollouts in which Foxglove shows which dimensions each side owns.

:class:`OwnershipRecorder` writes one composite rollout with
:class:`stages.sim.mcap.writer.EpisodeWriter`:

- the scene (``/scene/collision``, ``/scene/visual``) drawn from a copy of the model whose
  finger links are coloured by owner: **blue** = Task A (preserved, holding), **orange** =
  Task B (released; the wrist is always Task B's), so the 3D panel shows the split;
- ``/ownership`` (JSON, once at the start and at every phase change): the phase
  (``init``, ``transition``, ``concurrent``), the mask digits, the Task-A and Task-B fingers
  and action dimensions by name (space-separated strings);
- ``/ownership/joints`` (numbers, every frame): per action dimension who writes it in the
  current phase, :data:`OWNER_CODES` (1 Task A, 2 Task B, 3 both: the rows without masks);
- ``/action/task_a``, ``/action/task_b`` (numbers, every frame): the two sides' commands on
  every dimension (NaN where a side does not write), and ``/phase`` (0, 1, 2);
- ``/tf`` and ``/contacts`` as every stage's samples.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np

from stages.sim.mcap.contacts import contacts_from_data
from stages.sim.mcap.writer import EpisodeWriter

__all__ = [
    "COLOURS",
    "OWNER_CODES",
    "PHASES",
    "OwnershipRecorder",
    "finger_link_owners",
    "owner_codes",
    "ownership_model",
]

COLOURS = {"task_a": (0.20, 0.45, 0.95, 1.0), "task_b": (0.95, 0.55, 0.10, 1.0)}
"""RGBA of the links each side owns."""

PHASES = ("init", "transition", "concurrent")


def finger_link_owners(
    model: mujoco.MjModel, finger_joints: Mapping[str, Sequence[str]], mask: str
) -> dict[int, str]:
    """Body id -> owner (``task_a``/``task_b``) of every finger link: a body belongs to the
    finger whose joint it (or its nearest jointed ancestor) carries.

    Args:
        model: the scene model.
        finger_joints: finger name -> its joints, in mask order.
        mask: mask digits in the same order (1 = Task A).
    """
    owner_of_body: dict[int, str] = {}
    for (finger, joints), digit in zip(finger_joints.items(), mask, strict=True):
        side = "task_a" if digit == "1" else "task_b"
        for j in joints:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if jid < 0:
                raise ValueError(f"finger {finger}: joint {j!r} is not in the model")
            owner_of_body[int(model.jnt_bodyid[jid])] = side
    out: dict[int, str] = {}
    for b in range(1, model.nbody):
        a = b
        while a > 0 and a not in owner_of_body:
            a = int(model.body_parentid[a])
        if a > 0:
            out[b] = owner_of_body[a]
    return out


def ownership_model(model: mujoco.MjModel, owners: Mapping[int, str]) -> mujoco.MjModel:
    """A copy of ``model`` whose geoms on owned bodies carry their owner's colour."""
    m = model.__copy__()
    for g in range(m.ngeom):
        side = owners.get(int(m.geom_bodyid[g]))
        if side is not None:
            m.geom_matid[g] = -1
            m.geom_rgba[g] = COLOURS[side]
    return m


OWNER_CODES = {"task_a": 1, "task_b": 2, "both": 3}
"""``/ownership/joints`` values: who writes a dimension in the current phase (3: both sides, as
in the rows without masks)."""


def owner_codes(task_a: np.ndarray, task_b: np.ndarray) -> np.ndarray:
    """Per action dimension: 1 = Task A writes it, 2 = Task B, 3 = both, 0 = neither."""
    return np.asarray(task_a, dtype=int) + 2 * np.asarray(task_b, dtype=int)


class OwnershipRecorder:
    """Writes every ``every``-th control step of one composite rollout (see the module).

    Args:
        path: the ``.mcap`` file (written atomically).
        model: the composite scene's model.
        finger_joints: finger name -> joints, in mask order.
        mask: the rollout's finger mask digits (1 = Task A), for the links' colours.
        action_layout: names of the action dimensions.
        metadata: string key/values (pair, method, seed, outcome).
        dt: seconds per control step.
        every: control steps per frame (>= 1).
    """

    def __init__(
        self,
        path: Path,
        model: mujoco.MjModel,
        finger_joints: Mapping[str, Sequence[str]],
        mask: str,
        action_layout: Sequence[str],
        metadata: Mapping[str, str],
        dt: float,
        every: int = 1,
    ):
        if every < 1:
            raise ValueError(f"every must be >= 1 step, got {every}")
        self.layout = list(action_layout)
        self.mask, self.dt, self.every = mask, float(dt), int(every)
        self.fingers = list(finger_joints)
        owners = finger_link_owners(model, finger_joints, mask)
        self.writer = EpisodeWriter(
            path, ownership_model(model, owners), metadata=dict(metadata), overwrite=True
        )
        self.steps = 0
        self._last: tuple | None = None

    def __enter__(self) -> OwnershipRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.writer.close(discard=exc_type is not None)

    def update_metadata(self, metadata: Mapping[str, str]) -> None:
        """Adds key/values (e.g. the outcome) to the episode metadata."""
        self.writer.update_metadata(dict(metadata))

    def _ownership(self, t: float, phase: str, a: np.ndarray, b: np.ndarray) -> None:
        digits = zip(self.fingers, self.mask, strict=True)
        self.writer.write_json(
            "/ownership",
            t,
            {
                "phase": phase,
                "mask": self.mask,
                "task_a_fingers": " ".join(f for f, d in digits if d == "1"),
                "task_b_fingers": " ".join(
                    f for f, d in zip(self.fingers, self.mask, strict=True) if d == "0"
                ),
                "task_a_actions": " ".join(n for n, m in zip(self.layout, a, strict=True) if m),
                "task_b_actions": " ".join(n for n, m in zip(self.layout, b, strict=True) if m),
            },
        )

    def __call__(
        self,
        data: mujoco.MjData,
        phase: str,
        task_a: np.ndarray,
        task_b: np.ndarray,
        a_task_a: np.ndarray | None = None,
        a_task_b: np.ndarray | None = None,
    ) -> None:
        """Records one control step.

        Args:
            data: the composite data after the step.
            phase: one of :data:`PHASES`.
            task_a: the dimensions Task A writes in this phase.  # (n_action,) bool
            task_b: the dimensions Task B writes in this phase.  # (n_action,) bool
            a_task_a: Task A's command (full width; shown on its dimensions only).
            a_task_b: Task B's command (full width; shown on its dimensions only).
        """
        if phase not in PHASES:
            raise ValueError(f"phase {phase!r} is not one of {PHASES}")
        a, b = np.asarray(task_a, dtype=bool), np.asarray(task_b, dtype=bool)
        if a.shape != (len(self.layout),) or b.shape != a.shape:
            raise ValueError(
                f"ownership masks of shapes {a.shape}, {b.shape}; the action layout has "
                f"{len(self.layout)} dimensions"
            )
        self.steps += 1
        t = self.steps * self.dt
        key = (phase, a.tobytes(), b.tobytes())
        if key != self._last:
            self._last = key
            self._ownership(t, phase, a, b)
        if self.steps % self.every:
            return
        codes = owner_codes(a, b)
        cmd_a = np.full(len(self.layout), np.nan)
        cmd_b = cmd_a.copy()
        if a_task_a is not None:
            cmd_a = np.where(a, np.asarray(a_task_a, dtype=float), np.nan)
        if a_task_b is not None:
            cmd_b = np.where(b, np.asarray(a_task_b, dtype=float), np.nan)
        self.writer.write_frame(
            t,
            data,
            contacts=contacts_from_data(self.writer.model, data, None),
            numeric={
                "/ownership/joints": dict(zip(self.layout, codes.tolist(), strict=True)),
                "/action/task_a": dict(zip(self.layout, cmd_a.tolist(), strict=True)),
                "/action/task_b": dict(zip(self.layout, cmd_b.tolist(), strict=True)),
                "/phase": {"phase": PHASES.index(phase)},
            },
        )
