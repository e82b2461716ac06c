"""The probes of ``benchmarks.composite_offsets``: a constant Task-B residual and the runtime's
slots with a recording hook.

:class:`ConstantResidual` answers the same correction for every observation (optionally ramped
in over the first steps of Task B); :class:`Probed` is :class:`~stages.compose.slots.HeldSlots`
with an ``on_step`` hook that records, per rollout, into :data:`PROBE`: the fixture hinge's
largest angle in the concurrent stage, the first object-fixture contact, the released
fingertips' closest approach to the grip site, the largest deviation of the written wrist action
from ``a_B + offset`` (0: the offset goes through exactly), and, with ``continue_after_drop``,
the step of the first drop (the rollout goes on). With ``remove_object`` the object is taken out
of the scene at Task B's start.
"""

from __future__ import annotations

import collections

import mujoco
import numpy as np

from stages.compose.slots import HeldSlots


class ConstantResidual:
    """A :class:`~stages.compose.protocol.ResidualPolicy` that answers ``u`` for every
    observation (its observation is computed by the runtime and ignored); with ``ramp`` > 0,
    ``u`` scaled by ``min(1, t / ramp)`` at concurrent step ``t`` (1, 2, ...) of each row (the
    rows' steps from :class:`Probed`)."""

    def __init__(self, u: np.ndarray, obs_dim: int = 0, ramp: int = 0):
        self.u = np.asarray(u, dtype=np.float64)
        self.act_dim, self.obs_dim = len(self.u), int(obs_dim)
        self.ramp = int(ramp)
        self.meta: dict = {}

    def act(self, obs: np.ndarray) -> np.ndarray:
        scale = np.ones(len(obs))
        if self.ramp > 0:
            scale = np.minimum(1.0, (np.asarray(PROBE.t_rows, dtype=np.float64) + 1) / self.ramp)
        PROBE.scales = scale
        return scale[:, None] * self.u[None, :]


class _Probe:
    """What the hook records, per rollout, for the current batch."""

    def __init__(self):
        self.offset = np.zeros(3)
        self.continue_after_drop = False
        self.remove_object = False
        self.t_rows: list[int] = []  # the concurrent rows' steps so far (before this step)
        self.scales = None  # the residual's scale per row at this step (ramp)
        self.reset()

    def reset(self):
        self.data = collections.defaultdict(
            lambda: {
                "max_hinge": float("-inf"),
                "first_fixture_touch": None,
                "tip_site_min": float("inf"),
                "wrist_dev": 0.0,
                "drop_step": None,
                "b_steps_seen": 0,
            }
        )


PROBE = _Probe()


class Probed(HeldSlots):
    """The runtime's slots with a recording hook (and, optionally, drops that do not end a
    rollout)."""

    def __init__(self, *a, **k):
        k["on_step"] = self._probe
        super().__init__(*a, **k)
        self._last_ab = None
        act = self.pol_b.act

        def act_b(hist, rows):
            out = act(hist, rows)
            self._last_ab = np.array(out, dtype=np.float64)
            return out

        self.pol_b.act = act_b
        pool = self.pool
        hand = pool.cs.scene.hand
        names = list(hand.finger_joints)
        released = {names[j] for j in pool.released}
        self._tips = [
            mujoco.mj_name2id(pool.cs.model, mujoco.mjtObj.mjOBJ_BODY, f.tip_body)
            for f in hand.fingers
            if all(j in released for j in f.joints)
        ]

    def _probe(self, rows, phase, acts):
        if phase != "concurrent":
            return
        pool, cs = self.pool, self.pool.cs
        for j, i in enumerate(rows):
            s, d = self.slots[i], pool.datas[i]
            rec = PROBE.data[s.g]
            rec["b_steps_seen"] += 1
            rec["max_hinge"] = max(rec["max_hinge"], float(d.qpos[cs.fixture_qadr]))
            if rec["first_fixture_touch"] is None:
                for c in d.contact[: d.ncon]:
                    g1, g2 = c.geom1, c.geom2
                    if (cs.object_geom[g1] and cs.fixture_geom[g2]) or (
                        cs.object_geom[g2] and cs.fixture_geom[g1]
                    ):
                        rec["first_fixture_touch"] = s.t + 1
                        break
            site = d.site_xpos[cs.fixture_site]
            for b in self._tips:
                dist = float(np.linalg.norm(d.xpos[b] - site))
                rec["tip_site_min"] = min(rec["tip_site_min"], dist)
            scale = 1.0 if PROBE.scales is None else float(PROBE.scales[j])
            want = self._last_ab[j, :3] + scale * PROBE.offset
            dev = np.abs(np.asarray(acts[j][:3]) - want).max()
            rec["wrist_dev"] = max(rec["wrist_dev"], float(dev))

    def _begin_b(self, i):
        super()._begin_b(i)
        if PROBE.remove_object:  # the object teleported far away (it then falls freely)
            m, d = self.pool.models[i], self.pool.datas[i]
            body = self.pool.cs.scene.object_body_id
            jnt = m.body_jntadr[body]
            qa, da = m.jnt_qposadr[jnt], m.jnt_dofadr[jnt]
            d.qpos[qa : qa + 7] = (0.0, 3.0, 1.0, 1.0, 0.0, 0.0, 0.0)
            d.qvel[da : da + 6] = 0.0
            mujoco.mj_forward(m, d)

    def _step_concurrent(self):
        PROBE.t_rows = [self.slots[i].t for i in self.rows("b")]
        PROBE.scales = None
        super()._step_concurrent()

    def _after_step(self, i):
        ok = super()._after_step(i)
        if not ok and PROBE.continue_after_drop:
            rec = PROBE.data[self.slots[i].g]
            if rec["drop_step"] is None:
                rec["drop_step"] = (self.slots[i].stage, self.slots[i].t)
            return True
        return ok
