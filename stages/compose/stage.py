"""The compose stage: DexCompose's Task-B and FullRes. residuals, trained with rsl-rl's PPO,
one work item per residual, after the stabilize stage (the paper's training order).

Items (:meth:`Compose.plan`, global order): per kind of ``compose.kinds`` in
:data:`~stages.compose.config.KINDS` order, one per pair (Task A major): the masked Task-B
residuals, the FullRes. residuals (every action dimension, no masks: the paper's FullRes.
baseline) and, for the −Finger row (mask 11111), its wrist-only Task-B residuals. With
``num_shards`` = the item count every shard trains one. Each item is a pure function of
(params, seed, item index, upstream artifacts): its seed is ``item_seed(seed, index)``.

A Task-B residual trains with its Task A's stabilizer from the stabilize stage's artifact
running alongside, frozen (``task_b_nofinger``: the ``stabilizer_nofinger`` one; read
through :mod:`stages.stabilize.reader`; a missing one is refused in the plan, naming it), or
with ``q_hold`` on the preserved joints under ``compose.task_b_stabilizer: hold``; FullRes.
runs none (its definition). The environments take the stabilizer's bound and the transition
from ``stabilize.env`` (the runtime's one transition: ``compose.env.transition_steps`` must
equal it) and the Task-B bounds and episodes from ``compose.env``
(:func:`stages.compose.config.residual_env`). Shard layout, resume and caching:
:mod:`stages.compose.training` (``residuals/<name>/``, ``<name>``
``<kind>__<TaskA>__<TaskB>``; a run's cache key includes the stabilize artifact's id where a
stabilizer runs alongside).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from pipeline.config import config_to_dict
from pipeline.registry import ItemContext, ItemResult, Stage, register
from stages.compose.config import KINDS, STABILIZER_OF, ComposeConfig, residual_env
from stages.compose.envs import env_source, make_residual_env
from stages.compose.training import ResidualItem, ResidualStage, train_item
from stages.stabilize.reader import stabilizer_dir

__all__ = ["Compose", "ResidualItem"]


@register
class Compose(ResidualStage, Stage):
    name = "compose"
    summary = "DexCompose's Task-B and FullRes. residuals with rsl-rl PPO, stabilizers alongside"
    config = ComposeConfig
    inputs = (
        "decompose",
        "contacts",
        "held_states",
        "held_policy",
        "release",
        "primitives",
        "stabilize",
    )
    outputs = "residuals/<name>/: residual.pt, residual.json, curves.csv, tb/, summary.json"
    uses_cache = True

    def plan(self, cfg: ComposeConfig, upstream: Mapping, repo_root: Path) -> list[ResidualItem]:
        stab = upstream["stabilize"]
        senv = stab.config.env
        env = residual_env(senv.beta, senv.episode_steps, senv.transition_steps, cfg.env)
        items: list[ResidualItem] = []
        for kind in (k for k in KINDS if k in cfg.kinds):
            for a in cfg.task_a:
                alongside = None
                if kind in STABILIZER_OF and cfg.task_b_stabilizer == "trained":
                    nofinger = STABILIZER_OF[kind] == "stabilizer_nofinger"
                    alongside = stabilizer_dir(stab.shard_dirs, a, nofinger=nofinger)
                items += [
                    ResidualItem(
                        kind, a, b, env_source(kind, a, b, cfg.task_b, upstream, env), alongside
                    )
                    for b in cfg.task_b
                ]
        return items

    def process(self, item: ResidualItem, ctx: ItemContext) -> ItemResult:
        recorded = config_to_dict(item.source.env)
        ppo = ctx.cfg.ppo(item.kind, item.task_b)
        return train_item(item, ctx, ppo, recorded, make_residual_env)
