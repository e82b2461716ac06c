"""One skill's share of the primitives stage: expert evaluation, demonstrations, behaviour
cloning, the frozen policy's evaluation and MCAP samples.

Random streams (independent of shard and worker counts): every episode's generator is
:func:`episode_rng` of (seed, skill, stream, episode index); the expert and the policy are
evaluated on the same episodes (stream ``EVAL`` of ``seed``), demonstrations on their own
(``DEMO``, with the noise from ``NOISE``) and DAgger rollouts on theirs (``DAGGER``, index
``round * 1_000_000 + k``), all three of the training seed ``cfg.training_seed``, which also
seeds the network's initialization and its training batches. A stream is part of every key, so
no evaluation episode is a demonstration's or a DAgger rollout's, whatever the two seeds.

A skill in ``primitives.lock.skills`` (:mod:`stages.primitives.locking`): demonstration ``k`` is
locked when a draw of stream ``LOCK`` (training seed, index ``k``) falls below ``lock.fraction``,
with its fingers and curl drawn from the same generator; its ``eval_episodes`` locked evaluation
episodes (controllers ``expert_locked`` and ``policy_locked``) are those of stream
``EVAL_LOCKED`` of ``seed``, their locks from ``LOCK_EVAL``. Other skills draw nothing from
these streams, so their demonstrations, policies and evaluations do not depend on the setting.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from stages.held.skills import get_skill
from stages.policies.training import TrainConfig
from stages.primitives import registry
from stages.primitives.config import PrimitivesConfig
from stages.primitives.demos import (
    Episode,
    dagger_episode,
    dart_sigma,
    expert_episode,
    policy_episode,
)
from stages.primitives.locking import FingerLock, draw_lock
from stages.primitives.policy import FlowSkillPolicy, SkillFlowConfig, load_policy, save_policy
from stages.primitives.policy_train import fine_tune, train_policy

__all__ = [
    "DAGGER",
    "DEMO",
    "EVAL",
    "EVAL_LOCKED",
    "LOCK",
    "LOCK_EVAL",
    "NOISE",
    "SkillItem",
    "build_skill",
    "demo_locks",
    "episode_rng",
    "eval_locked_rng",
    "eval_locks",
    "make_env",
    "with_lock",
]

DEMO, NOISE, EVAL, DAGGER, LOCK, EVAL_LOCKED, LOCK_EVAL = 0, 1, 2, 3, 4, 5, 6
LOCKED = "_locked"  # suffix of the controllers evaluated on locked episodes
POLICIES_DIR = "policies"
MCAP_DIR = "mcap"


class SkillItem(NamedTuple):
    """One skill to build.

    Attributes:
        skill: skill name.
        scene_cfg: the contacts stage's scene config.
        object_dir: the decompose directory of a Task-A skill's object ("" for Task B).
        references: a Task-A skill's held-state reference actions (None for Task B).
    """

    skill: str
    scene_cfg: Any
    object_dir: str
    references: Any = None


def episode_rng(seed: int, skill: str, stream: int, index: int) -> np.random.Generator:
    """The generator of one episode (PCG64 over seed, the skill name's CRC-32, stream, index)."""
    key = [int(seed), zlib.crc32(skill.encode()), int(stream), int(index)]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))


def make_env(cfg: PrimitivesConfig, item: SkillItem):
    """The skill's environment with the stage's settings."""
    factory = registry.env_factory(item.skill)
    if item.skill in registry.TASK_A:
        e = cfg.env
        return factory(
            item.scene_cfg,
            object_dir=item.object_dir,
            references=item.references,
            control_dt=e.control_dt,
            max_steps=e.max_steps,
            hold_steps=e.hold_steps,
            object_range=e.object_range,
            start_range=e.start_range,
        )
    return factory(item.scene_cfg)


def _lock(cfg: PrimitivesConfig, env, expert, rng: np.random.Generator) -> FingerLock:
    """A lock for ``env``'s hand drawn from ``rng`` (:func:`~stages.primitives.locking.
    draw_lock` with the stage's curl)."""
    scene = env.scene
    upper = scene.model.jnt_range[scene.model.dof_jntid[scene.finger_dof_adr], 1]
    return draw_lock(
        rng, scene.hand, type(expert), scene.hand.pose_vector("open"), upper, cfg.lock.curl
    )


def demo_locks(cfg: PrimitivesConfig, env, expert, skill: str) -> list[FingerLock | None]:
    """Each demonstration's lock (None: unlocked), from stream LOCK of the training seed."""
    if skill not in cfg.lock.skills:
        return [None] * cfg.demos
    out: list[FingerLock | None] = []
    for k in range(cfg.demos):
        rng = episode_rng(cfg.training_seed, skill, LOCK, k)
        out.append(_lock(cfg, env, expert, rng) if rng.random() < cfg.lock.fraction else None)
    return out


def eval_locks(cfg: PrimitivesConfig, env, expert, skill: str) -> list[FingerLock]:
    """The locked evaluation episodes' locks (stream LOCK_EVAL of the evaluation seed)."""
    if skill not in cfg.lock.skills:
        return []
    return [
        _lock(cfg, env, expert, episode_rng(cfg.seed, skill, LOCK_EVAL, k))
        for k in range(cfg.eval_episodes)
    ]


def with_lock(env, lock: FingerLock | None, run):
    """``run()`` with ``env.locked`` set to ``lock`` (reset to None after)."""
    env.locked = lock
    try:
        return run()
    finally:
        env.locked = None


def _row(
    skill: str, controller: str, k: int, e: Episode, lock: FingerLock | None = None
) -> dict[str, Any]:
    return {
        "skill": skill,
        "controller": controller,
        "episode": k,
        "locked": "" if lock is None else lock.label(),
        "success": bool(e.success),
        "steps": int(e.steps),
        "time_to_success": float(e.time_to_success),
        "failure_reason": e.failure_reason,
        "progress": float(e.progress),
    }


def _eval_rows(
    cfg: PrimitivesConfig,
    env,
    skill: str,
    controller: str,
    locks: list[FingerLock],
    run: Callable[[np.random.Generator], Episode],
) -> list[dict[str, Any]]:
    """``controller``'s evaluation rows: ``eval_episodes`` plain episodes (stream EVAL of the
    evaluation seed), then one locked episode per lock of ``locks`` (``controller`` +
    :data:`LOCKED`; stream EVAL_LOCKED). ``run(rng)`` runs one episode of the controller."""
    rows = [
        _row(skill, controller, k, run(episode_rng(cfg.seed, skill, EVAL, k)))
        for k in range(cfg.eval_episodes)
    ]
    rows += [
        _row(
            skill,
            controller + LOCKED,
            k,
            with_lock(env, lock, lambda k=k: run(eval_locked_rng(cfg, skill, k))),
            lock,
        )
        for k, lock in enumerate(locks)
    ]
    return rows


def _net_config(cfg: PrimitivesConfig, env) -> SkillFlowConfig:
    p = cfg.policy
    return SkillFlowConfig(
        init_seed=cfg.training_seed,
        obs_dim=env.obs_dim,
        action_dim=env.action_dim,
        history=p.history,
        horizon=p.horizon,
        width=p.width,
        depth=p.depth,
        sampler_steps=p.sampler_steps,
    )


def build_skill(cfg: PrimitivesConfig, item: SkillItem, out_dir: Path) -> dict[str, Any]:
    """Build one skill: writes ``policies/<skill>/`` and ``mcap/<skill>_*.mcap`` under
    ``out_dir`` and returns the demonstrations and evaluation rows (for ``write_shard``)."""
    torch.set_num_threads(cfg.threads)
    env = make_env(cfg, item)
    expert = registry.expert_class(item.skill)()
    name, train_seed = item.skill, cfg.training_seed
    t0 = time.process_time()
    locks = eval_locks(cfg, env, expert, name)
    rows = _eval_rows(cfg, env, name, "expert", locks, lambda rng: expert_episode(env, expert, rng))
    d = cfg.dart
    sigma = dart_sigma(env.action_dim, d.wrist_pos, d.wrist_rot, d.joints)
    demo_lock = demo_locks(cfg, env, expert, name)
    demos = [
        with_lock(
            env,
            demo_lock[k],
            lambda k=k: expert_episode(
                env,
                expert,
                episode_rng(train_seed, name, DEMO, k),
                sigma,
                episode_rng(train_seed, name, NOISE, k),
                rho=d.rho,
                tail=cfg.demo_tail,
            ),
        )
        for k in range(cfg.demos)
    ]
    t1 = time.process_time()
    p = cfg.policy
    train_cfg = TrainConfig(steps=p.steps, batch_size=p.batch_size, lr=p.lr, seed=train_seed)
    net, losses = train_policy(demos, _net_config(cfg, env), train_cfg, threads=cfg.threads)
    net, losses, dagger_rows = _dagger(cfg, env, expert, item.skill, demos, net, losses)
    path = save_policy(
        out_dir / POLICIES_DIR / name,
        name,
        net,
        extra={
            "final_loss": float(np.mean(losses[-50:])),
            "demos": cfg.demos,
            "dagger_rounds": cfg.dagger.rounds,
        },
        execute=p.execute,
        ensemble=p.ensemble,
        ensemble_decay=p.ensemble_decay,
    )
    t2 = time.process_time()
    policy = load_policy(path)  # evaluate what was stored

    rows += _eval_rows(
        cfg, env, name, "policy", locks, lambda rng: policy_episode(env, policy, rng)
    )
    t3 = time.process_time()
    mcaps = _write_mcaps(cfg, env, expert, policy, item, out_dir)
    cpu = {"demos_and_expert_eval": t1 - t0, "train": t2 - t1, "policy_eval": t3 - t2}
    return {
        "skill": name,
        "demos": demos,
        "demo_locks": demo_lock,
        "rows": rows,
        "dagger": dagger_rows,
        "losses": losses,
        "mcap": mcaps,
        "cpu_s": cpu,
        "dt": env.control_dt,
        "obs_dim": env.obs_dim,
    }


def eval_locked_rng(cfg: PrimitivesConfig, skill: str, k: int) -> np.random.Generator:
    """The generator of locked evaluation episode ``k`` (stream EVAL_LOCKED of the seed)."""
    return episode_rng(cfg.seed, skill, EVAL_LOCKED, k)


def _dagger(cfg: PrimitivesConfig, env, expert, name: str, demos, net, losses):
    """``cfg.dagger.rounds`` DAgger rounds: the current policy drives ``episodes`` rollouts on
    stream DAGGER, the expert labels them, and the network goes on training on the
    demonstrations and every round's rollouts. Returns the network, all losses and one row per
    rollout (round, episode, the driving policy's success)."""
    g, p = cfg.dagger, cfg.policy
    data, rows = list(demos), []
    for r in range(g.rounds):
        policy = FlowSkillPolicy(name, net, 0, p.execute, p.ensemble, p.ensemble_decay)
        for k in range(g.episodes):
            rng = episode_rng(cfg.training_seed, name, DAGGER, r * 1_000_000 + k)
            e = dagger_episode(env, expert, policy, rng)
            data.append(e)
            rows.append({"round": r, "episode": k, "success": bool(e.success)})
        tune = TrainConfig(
            steps=g.steps,
            batch_size=p.batch_size,
            lr=g.lr,
            seed=cfg.training_seed * 1000 + r + 1,
        )
        net, more = fine_tune(net, data, tune, threads=cfg.threads)
        losses = [*losses, *more]
    return net, losses, rows


def _write_mcaps(cfg, env, expert, policy: FlowSkillPolicy, item, out_dir: Path) -> list[str]:
    """Re-run the first ``mcap_samples`` evaluation episodes of the expert and the policy with
    a recorder (the same generators: the same episodes)."""
    written: list[str] = []
    locks = eval_locks(cfg, env, expert, item.skill)[: cfg.mcap_samples]
    runs = [(c, k, None) for k in range(cfg.mcap_samples) for c in ("expert", "policy")]
    runs += [("policy" + LOCKED, k, lock) for k, lock in enumerate(locks)]
    for controller, k, lock in runs:
        rel = f"{MCAP_DIR}/{item.skill}_{controller}_{k:04d}.mcap"
        meta = {"stage": "primitives", "skill": item.skill, "controller": controller}
        if lock is not None:
            meta["locked"] = lock.label()
        with env.recorder(Path(out_dir) / rel, meta) as rec:
            env.on_substep = rec
            try:
                if lock is not None:
                    rng = eval_locked_rng(cfg, item.skill, k)
                    e = with_lock(env, lock, lambda rng=rng: policy_episode(env, policy, rng))
                elif controller == "expert":
                    e = expert_episode(env, expert, episode_rng(cfg.seed, item.skill, EVAL, k))
                else:
                    e = policy_episode(env, policy, episode_rng(cfg.seed, item.skill, EVAL, k))
            finally:
                env.on_substep = None
            rec.update_metadata({"success": str(e.success), "reason": e.failure_reason})
        written.append(rel)
    return written


def object_dir_of(skill: str, objects) -> str:
    """The decompose directory of a Task-A skill's object ("" for other skills)."""
    if skill not in registry.TASK_A:
        return ""
    object_id = get_skill(skill).object_id
    return str(objects[object_id]) if object_id in objects else ""
