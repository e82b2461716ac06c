"""The Task-A scripted expert: held_states' phase pipeline as a per-step controller.

Privileged: it knows the object's true position. It uses one grasp of the environment's grasp
library (IK seed grasps that hold at rest, :func:`stages.primitives.task_a_env.grasp_library`;
by default the first, or one drawn per episode) and shifts it with the object. Its action
at control step ``t`` follows the phases of :func:`stages.held_states.simulate.execute_grasp`,
preceded by a reach from the start pose:

1. **reach** (``reach_seconds``): from the start pose to ``clearance`` above the approach pose,
   fingers moving to the pre-shape;
2. **approach** (``phases.approach_seconds`` + the clearance's share): down to the grasp pose;
3. **close and squeeze** (``phases.close_seconds``), **settle** (``phases.settle_seconds``);
4. **lift** by the skill's height (``phases.lift_seconds``), **tilt** (PourMug,
   ``phases.tilt_seconds``), then **hold** the final targets.

Each phase is a smoothstep between its end actions. Until closing starts the grasp follows the
object's current position (so a nudged object is still grasped where it lies); from then on it is
fixed.
"""

from __future__ import annotations

import mujoco
import numpy as np

from stages.held.fingers import object_pose
from stages.held_states.simulate import squeeze_targets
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
        grasp: which library grasp every episode uses (an index), or -1: one drawn per episode
            (multimodal demonstrations: a two-observation policy cannot tell which grasp an
            episode goes for, so the default is one grasp).
    """

    def __init__(self, reach_seconds: float = 0.4, clearance: float = 0.04, grasp: int = 0):
        self.reach_seconds = float(reach_seconds)
        self.clearance = float(clearance)
        self.grasp = int(grasp)
        self.grasp_index = -1

    def reset(self, env: TaskAEnv) -> None:
        scene, ph = env.scene, env.phases
        grasps = env.grasps
        if self.grasp < 0:
            self.grasp_index = int(env.expert_rng.integers(len(grasps)))
        else:
            self.grasp_index = self.grasp % len(grasps)
        grasp = grasps[self.grasp_index].copy()
        hand = scene.hand
        scratch = mujoco.MjData(scene.model)
        open_q = scene.pose_ctrl(scratch, hand.pose_vector("open"))[6:]
        curl = scene.pose_ctrl(scratch, hand.pose_vector("neutral"))
        curl[6:] -= open_q
        preshape = grasp.copy()
        preshape[6:] = open_q + ph.preshape * (grasp[6:] - open_q)
        squeezed = squeeze_targets(scene, grasp, preshape, ph.squeeze, curl)
        lifted = squeezed.copy()
        lifted[2] += env.skill.lift_height
        final = lifted.copy()
        final[3] += env.skill.tilt
        high = preshape.copy()
        high[:3] += np.asarray(ph.approach) + np.array([0.0, 0.0, self.clearance])
        self.start = env.start_action.copy()
        approach = ph.approach_seconds * (1.0 + self.clearance / max(ph.approach[2], 1e-3))
        tilt = ph.tilt_seconds if env.skill.tilt != 0.0 else 0.0
        # (end action, seconds, follows the object)
        self.phases = [
            (high, self.reach_seconds, True),
            (preshape, approach, True),
            (squeezed, ph.close_seconds, False),
            (squeezed, ph.settle_seconds, False),
            (lifted, ph.lift_seconds, False),
            (final, tilt, False),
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
