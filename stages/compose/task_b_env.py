"""The Task-B residual's training environment (π_B^res, per pair; issue 28), a
:class:`~stages.compose.protocol.ResidualEnv`.

:class:`TaskBResidualEnv`: an episode restores a held state drawn from the library (exact), runs
the runtime's scripted transition (:mod:`stages.compose.runtime`; the stabilizer given, if any,
on the preserved joints, else ``q_hold``), places the fixture at a pose drawn from Task B's pose
range, and hands over: from then on every step the frozen Task-B policy acts on its own
observation and the residual ``u ∈ [-1, 1]^D`` is added to its action on the residual's
dimensions (``a_B + β ⊙ u``; D = the Task-B-owned dimensions, the wrist and the released
fingers, or all 28 with ``full``), the action synthesized as the runtime does
(:func:`~stages.compose.acting.compose_actions`: masked rows ``M_A ⊙ a_A + M_B ⊙ a_B``;
``full`` is the FullRes. baseline: no masks, no stabilizer, Task B writes every dimension).

Observation: :func:`~stages.compose.terms.task_b_residual_obs` (33 + 13 + 3 + 5 + D + 28).
Reward: :func:`~stages.compose.terms.task_b_reward` (fixture progress increase, success bonus,
object-to-palm distance penalty as its increase since the previous step, residual regularizer,
drop penalty). Terminates on a drop or
at Task B's success (``info["success"]``); truncates at ``max_episode_steps`` (Task B's time
limit by default). Episode ``e`` of environment ``i`` draws from ``item_rng(item_seed(seed, i),
e)``.
"""

from __future__ import annotations

import numpy as np

from pipeline.registry import item_rng, item_seed
from stages.compose.acting import (
    CONTACT_FORCE,
    ResidualBounds,
    compose_actions,
    residual_dims,
)
from stages.compose.protocol import ResidualPolicy, StepResult
from stages.compose.synthesis import METHODS, stabilizer_command
from stages.compose.terms import (
    TaskBView,
    TaskBWeights,
    phase,
    stabilizer_obs,
    task_b_residual_obs,
    task_b_reward,
)
from stages.compose.vec_env import RETAIN_TRANSLATION, CompositeVecEnv, PairWorld
from stages.primitives.reader import SKILL_FIXTURES, BatchedFlowPolicy, SkillError

__all__ = ["TaskBResidualEnv"]


class TaskBResidualEnv:
    """The Task-B residual's environment (module docstring).

    Args:
        world: the pair (with base policies).
        num_envs: environments.
        full: the FullRes. variant (residual on all 28 dimensions, no masks, no stabilizer).
        stabilizer: the Task-A stabilizer running alongside (None: q_hold; ignored by
            ``full``).
        bounds: the residuals' β.
        max_episode_steps: Task B's time limit (None: the skill's default).
        transition_steps: the scripted transition's length.
        weights: the reward weights.
        control_dt: seconds per control step.
        finger_mask: a finger mask overriding the pair's (the −Finger row's policies are
            trained with "11111"); None: the pair's.
        task_b_view: what the frozen Task-B policy reads of the preserved fingers (masked
            variant only; :class:`~stages.compose.terms.TaskBView`), as the runtime reads it.
    """

    def __init__(
        self,
        world: PairWorld,
        num_envs: int,
        full: bool = False,
        stabilizer: ResidualPolicy | None = None,
        bounds: ResidualBounds | None = None,
        max_episode_steps: int | None = None,
        transition_steps: int = 25,
        weights: TaskBWeights | None = None,
        control_dt: float = 0.02,
        finger_mask: str | None = None,
        task_b_view: str = "measured",
    ):
        if world.policy_b is None:
            raise SkillError("TaskBResidualEnv needs the pair's Task-B base policy")
        self.pool = p = CompositeVecEnv(world, num_envs, control_dt, finger_mask)
        self.method = METHODS["FullRes."] if full else METHODS["Ours"]
        self.stabilizer = None if full else stabilizer
        if self.stabilizer is not None and self.stabilizer.act_dim != len(p.preserved):
            raise SkillError(
                f"the stabilizer acts on {self.stabilizer.act_dim} joints; mask "
                f"{p.finger_mask} preserves {len(p.preserved)}"
            )
        self.bounds = bounds or ResidualBounds()
        self.weights = weights or TaskBWeights()
        self.dims = residual_dims(p, self.method.b_residual)
        self.num_envs, self.act_dim = p.num_envs, len(self.dims)
        self.obs_dim = 33 + 13 + 3 + len(p.cs.scene.hand.fingers) + self.act_dim + 28
        self.max_episode_steps = int(max_episode_steps or SKILL_FIXTURES[world.task_b][1])
        self.transition_steps = int(transition_steps)
        self.policy_b = BatchedFlowPolicy(world.policy_b, p.num_envs)
        hidden = () if full else p.preserved
        self.view = TaskBView(p.open_q, hidden, p.lo, p.hi, p.num_envs, task_b_view)
        n, a = p.num_envs, len(p.m_a)
        self.t = np.zeros(n, dtype=int)
        self.episode = np.zeros(n, dtype=int)
        self.prev_u = np.zeros((n, self.act_dim))
        self.prev_ua = np.zeros((n, len(p.preserved)))
        self.base = np.zeros((n, a))
        self.a_b = np.zeros((n, a))
        self.history: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.progress = np.zeros(n)
        self.disp = np.zeros(n)
        self._seeds = np.zeros(n, dtype=np.int64)

    # ---- episodes -------------------------------------------------------------------------

    def reset(self, seed: int) -> np.ndarray:
        self._seeds = np.array([item_seed(seed, i) for i in range(self.num_envs)])
        self.episode[:] = 0
        for i in range(self.num_envs):
            self._start(i)
        return self._observe(list(range(self.num_envs))).astype(np.float32)

    def _start(self, i: int) -> None:
        """Restore, transition, place the fixture, start the Task-B policy; sets ``a_b``."""
        p = self.pool
        for _ in range(8):  # a held state the transition drops is redrawn (rare)
            rng = item_rng(int(self._seeds[i]), int(self.episode[i]))
            k, s_b, s_pose = int(rng.integers(p.world.library.size)), *rng.integers(0, 2**62, 2)
            p.restore(i, k)
            self.prev_ua[i], self.base[i] = 0.0, p.q_hold[i]
            if self._transition(i):
                break
            self.episode[i] += 1
        p.place_fixture(i, p.cs.fixture.poses.sample(np.random.default_rng(int(s_pose))))
        self.policy_b.reset(i, int(s_b))
        self.view.start(i)
        self.history[i] = [self.view.obs(p.cs, p.datas[i], i)]
        self.t[i], self.prev_u[i] = 0, 0.0
        self.progress[i] = p.fixture_progress(i)
        self.disp[i] = p.displacement(i)
        self.a_b[i] = self.policy_b.act(np.stack([self._window(i)]), [i])[0]
        self.view.commanded(i, self.a_b[i])

    def _transition(self, i: int) -> bool:
        """The runtime's scripted transition of env ``i``; False if the object was dropped."""
        p = self.pool
        p.begin_transition(i)
        pres = 6 + p.preserved
        masked = self.method.masked != "none"
        for t in range(self.transition_steps):
            a = p.transition_action(i, (t + 1) / self.transition_steps, masked)
            if self.stabilizer is not None:
                obs = stabilizer_obs(
                    p.cs,
                    p.datas[i],
                    p.preserved,
                    self.prev_ua[i],
                    self.base[i],
                    phase(True, t * p.control_dt),
                    CONTACT_FORCE,
                )
                u = np.asarray(self.stabilizer.act(obs[None].astype(np.float32)))[0]
                u = np.clip(np.nan_to_num(u), -1.0, 1.0)
                self.base[i] = a.copy()
                beta = self.bounds.stabilizer_beta(p, p.preserved)
                a[pres] = stabilizer_command(p.q_hold[i, pres], u, beta, p.lo[pres], p.hi[pres])
                self.prev_ua[i] = u
            p.apply([i], a[None])
            p.step([i])
            if not p.retained(i):
                return False
        return True

    def _window(self, i: int) -> np.ndarray:
        h, size = self.history[i], self.policy_b.history
        w = h[-size:]
        return np.asarray([w[0]] * (size - len(w)) + w)

    def _observe(self, rows) -> np.ndarray:
        p = self.pool
        return np.stack(
            [
                task_b_residual_obs(
                    p.cs, p.datas[i], p.held_pos[i], self.prev_u[i], self.a_b[i], CONTACT_FORCE
                )
                for i in rows
            ]
        )

    # ---- stepping -------------------------------------------------------------------------

    def step(self, action: np.ndarray) -> StepResult:
        p, n = self.pool, self.num_envs
        u = np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64)), -1.0, 1.0)
        if u.shape != (n, self.act_dim):
            raise SkillError(f"action shape {u.shape}, expected ({n}, {self.act_dim})")
        rows = list(range(n))
        u_a = None
        if self.stabilizer is not None:
            obs_a = np.stack(
                [
                    stabilizer_obs(
                        p.cs,
                        p.datas[i],
                        p.preserved,
                        self.prev_ua[i],
                        self.base[i],
                        phase(False, p.datas[i].time - p.held_time[i]),
                        CONTACT_FORCE,
                    )
                    for i in rows
                ]
            )
            u_a = np.clip(np.nan_to_num(self.stabilizer.act(obs_a.astype(np.float32))), -1, 1)
            self.prev_ua[:] = u_a
        acts, self.base[:] = compose_actions(p, rows, self.method, self.a_b, u, u_a, self.bounds)
        p.apply(rows, acts)
        p.step(rows)
        reward = np.zeros(n)
        term, trunc = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        info: dict[str, np.ndarray] = {"success": np.zeros(n, dtype=bool)}
        ended = []
        for i in rows:
            self.t[i] += 1
            finite = bool(np.isfinite(p.datas[i].qpos).all())
            disp = p.displacement(i) if finite else 1.0
            dropped = not (finite and disp < RETAIN_TRANSLATION)  # not p.retained(i)
            prog = p.fixture_progress(i) if finite else self.progress[i]
            success = finite and p.fixture_success(i) and not dropped
            terms = task_b_reward(
                self.weights,
                prog - self.progress[i],
                success,
                disp,
                u[i],
                dropped,
                prev_displacement=self.disp[i],
                cap=RETAIN_TRANSLATION,
            )
            self.progress[i], self.disp[i] = prog, disp
            reward[i] = sum(terms.values())
            for k, v in terms.items():
                info.setdefault(f"reward/{k}", np.zeros(n))[i] = v
            info["success"][i] = success
            info.setdefault("progress", np.zeros(n))[i] = prog
            self.prev_u[i] = u[i]
            term[i] = dropped or success
            trunc[i] = not term[i] and self.t[i] >= self.max_episode_steps
            if finite:
                self.history[i] = [*self.history[i], self.view.obs(p.cs, p.datas[i], i)][
                    -self.policy_b.history :
                ]
            if term[i] or trunc[i]:
                ended.append(i)
        live = [i for i in rows if i not in ended]
        if live:
            self.a_b[live] = self.policy_b.act(np.stack([self._window(i) for i in live]), live)
            for i in live:
                self.view.commanded(i, self.a_b[i])
        final = np.zeros((n, self.obs_dim), dtype=np.float32)
        for i in ended:
            if np.isfinite(p.datas[i].qpos).all():
                final[i] = self._observe([i])[0]
            self.episode[i] += 1
            self._start(i)
        info["final_obs"] = final
        obs = self._observe(rows)
        return StepResult(obs.astype(np.float32), reward.astype(np.float32), term, trunc, info)
