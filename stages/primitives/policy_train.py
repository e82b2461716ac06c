"""Behaviour cloning of a base policy on demonstrations (:mod:`stages.primitives.demos`).

Every step ``t`` of every demonstration is a sample: the executed (noisy) observations
``obs[t - history + 1 .. t]`` (the first observation repeated before the start) and the clean
expert labels ``labels[t .. t + horizon - 1]`` (the last label repeated past the end).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from stages.policies.training import TrainConfig, Trainer
from stages.primitives.demos import Episode
from stages.primitives.policy import SkillFlowConfig, SkillFlowNet
from stages.primitives.skill import SkillError

__all__ = ["demo_arrays", "fine_tune", "train_policy"]


def demo_arrays(episodes: Sequence[Episode], history: int, horizon: int) -> dict[str, np.ndarray]:
    """Training samples of demonstrations: ``obs`` (N, history, obs_dim) and ``actions``
    (N, horizon, action_dim)."""
    obs_out, act_out = [], []
    for e in episodes:
        t_len = len(e.labels)
        if t_len == 0:
            continue
        t = np.arange(t_len)
        oi = np.clip(t[:, None] + np.arange(-history + 1, 1)[None, :], 0, None)
        ai = np.clip(t[:, None] + np.arange(horizon)[None, :], None, t_len - 1)
        obs_out.append(e.obs[oi])
        act_out.append(e.labels[ai])
    if not obs_out:
        raise SkillError("no demonstration steps to train on")
    return {"obs": np.concatenate(obs_out), "actions": np.concatenate(act_out)}


def train_policy(
    episodes: Sequence[Episode],
    net_cfg: SkillFlowConfig,
    train_cfg: TrainConfig,
    threads: int = 1,
) -> tuple[SkillFlowNet, list[float]]:
    """Train a :class:`SkillFlowNet` on demonstrations; returns it (eval mode) and its losses.

    The result is a pure function of the episodes, the configs and ``threads`` (torch's
    intra-op thread count, set for the call and restored).
    """
    arrays = demo_arrays(episodes, net_cfg.history, net_cfg.horizon)
    net = SkillFlowNet(net_cfg)
    net.fit_normalization(arrays)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        result = Trainer(net, arrays, train_cfg).run()
    finally:
        torch.set_num_threads(before)
    return net.eval(), result.losses


def fine_tune(
    net: SkillFlowNet,
    episodes: Sequence[Episode],
    train_cfg: TrainConfig,
    threads: int = 1,
) -> tuple[SkillFlowNet, list[float]]:
    """Go on training a trained :class:`SkillFlowNet` on (more) episodes, its normalization
    kept (DAgger's aggregated data); returns it (eval mode) and the losses."""
    arrays = demo_arrays(episodes, net.config.history, net.config.horizon)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        result = Trainer(net.train(), arrays, train_cfg).run()
    finally:
        torch.set_num_threads(before)
    return net.eval(), result.losses
