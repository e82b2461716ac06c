"""The Task-A scripted expert: held_states' phase pipeline as a per-step controller.

Privileged: it knows the object's true position and the environment's ``references``: the
reference actions of held states (the held_states stage: IK seed grasps that were closed,
squeezed, lifted, tilted and held and passed its disturbance test, object at rest at the table
centre). It uses one of them (by default the first, or one drawn per episode) and shifts it
with the object. From the reference it recovers the squeezed grasp (the reference less the
skill's lift and tilt); its action at control step ``t`` follows held_states' phases (the same
default timings), preceded by a reach from the start pose:

1. **reach** (``reach_seconds``): from the start pose to ``clearance`` above the approach pose
   (``approach`` above the grasp), fingers moving to the pre-shape (``preshape`` of the way
   from open to the squeezed grasp);
2. **approach** (``approach_seconds`` + the clearance's share): down to the grasp pose;
3. **close and squeeze** (``close_seconds``), **settle** (``settle_seconds``);
4. **lift** by the skill's height (``lift_seconds``), **tilt** (PourMug, ``tilt_seconds``),
   then **hold** the reference.

Each phase is a smoothstep between its end actions. Until closing starts the grasp follows the
object's current position (so a nudged object is still grasped where it lies); from then on it is
fixed.
"""

from __future__ import annotations

import numpy as np

from stages.held.fingers import object_pose
from stages.primitives.skill import Expert
from stages.primitives.task_a_env import TaskAEnv

__all__ = ["TaskAExpert"]


def _smooth(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return s * s * (3.0 - 2.0 * s)


class TaskAExpert(Expert):
    """Scripted grasp-lift-hold controller of one Task-A skill.

    Args:
        reach_seconds: duration of the reach from the start pose [s].
        clearance: extra height above the approach pose the reach ends at [m].
        grasp: which reference every episode uses (an index), or -1: one drawn per episode
            (multimodal demonstrations: a two-observation policy cannot tell which grasp an
            episode goes for, so the default is one grasp).
        approach: height of the approach pose above the grasp [m].
        preshape: pre-shape fingers: fraction of the way from open to the squeezed grasp.
        approach_seconds, close_seconds, settle_seconds, lift_seconds, tilt_seconds: phase
            durations [s] (held_states' defaults).
    """

    def __init__(
        self,
        reach_seconds: float = 0.4,
        clearance: float = 0.04,
        grasp: int = 0,
        approach: float = 0.04,
        preshape: float = 0.3,
        approach_seconds: float = 0.3,
        close_seconds: float = 0.3,
        settle_seconds: float = 0.15,
        lift_seconds: float = 0.5,
        tilt_seconds: float = 0.5,
    ):
        self.reach_seconds = float(reach_seconds)
        self.clearance = float(clearance)
        self.grasp = int(grasp)
        self.approach = float(approach)
        self.preshape = float(preshape)
        self.seconds = (approach_seconds, close_seconds, settle_seconds, lift_seconds, tilt_seconds)
        self.grasp_index = -1

    def reset(self, env: TaskAEnv) -> None:
        scene = env.scene
        grasps = env.references
        if self.grasp < 0:
            self.grasp_index = int(env.expert_rng.integers(len(grasps)))
        else:
            self.grasp_index = self.grasp % len(grasps)
        final = grasps[self.grasp_index].copy()
        lifted = final.copy()
        lifted[3] -= env.skill.tilt
        squeezed = lifted.copy()
        squeezed[2] -= env.skill.lift_height
        open_q = scene.hand.pose_vector("open")
        preshape = squeezed.copy()
        preshape[6:] = open_q + self.preshape * (squeezed[6:] - open_q)
        high = preshape.copy()
        high[2] += self.approach + self.clearance
        self.start = env.start_action.copy()
        approach_s, close_s, settle_s, lift_s, tilt_s = self.seconds
        approach_s *= 1.0 + self.clearance / max(self.approach, 1e-3)
        tilt_s = tilt_s if env.skill.tilt != 0.0 else 0.0
        # (end action, seconds, follows the object)
        self.phases = [
            (high, self.reach_seconds, True),
            (preshape, approach_s, True),
            (squeezed, close_s, False),
            (squeezed, settle_s, False),
            (lifted, lift_s, False),
            (final, tilt_s, False),
        ]
        self.rest_xy = env.scene.object_rest_pose[:2].copy()
        self.offset = env.object_offset.copy()
        self.dt = env.control_dt

    def _shift(self, action: np.ndarray, offset: np.ndarray) -> np.ndarray:
        out = action.copy()
        out[:2] += offset
        return out

    def act(self, env: TaskAEnv) -> np.ndarray:
        time = (env.t + 1) * self.dt  # the action is held until the end of this step
        begin, start = 0.0, self.start
        for k, (end, seconds, follow) in enumerate(self.phases):
            current = time < begin + seconds
            if follow and current:  # the grasp goes where the object lies now
                self.offset = object_pose(env.scene, env.data)[:2] - self.rest_xy
            target = self._shift(end, self.offset)
            if current:
                s = _smooth((time - begin) / seconds)
                return (1.0 - s) * start + s * target
            begin, start = begin + seconds, target
            if k == len(self.phases) - 1:
                return target
        return start
