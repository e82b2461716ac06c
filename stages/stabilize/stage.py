"""The stabilize stage: DexCompose's Task-A residual stabilizers π_A^res, trained with
rsl-rl's PPO, one work item per stabilizer, before the compose stage (which trains the Task-B
residuals with them running alongside: the paper's training order).

Items (:meth:`Stabilize.plan`, global order): per kind of ``stabilize.kinds`` in
:data:`~stages.compose.config.PER_SKILL` order, one per ``task_a`` skill: the stabilizer
(bounded corrections ``q_hold + β·u`` on the preserved joints, trained in isolation from the
held states with random wrist, released-finger and object disturbances:
:class:`stages.compose.residual_envs.StabilizerEnv`) on the union of the preserved fingers of
the skill's pairs' masks (over ``stabilize.task_b``), and for the −Finger row
(``stabilizer_nofinger``) one on every finger joint (mask 11111). With ``num_shards`` = the
item count every shard trains one. Each item is a pure function of (params, seed, item index,
upstream artifacts): its seed is ``item_seed(seed, index)``.

Shard layout, resume and caching are the compose stage's (:mod:`stages.compose.training`):
``residuals/<name>/`` with ``<name>`` ``<kind>__<TaskA>``; a run's checkpoints live in
``data/.cache/stabilize/runs/<key>``. Read through :mod:`stages.stabilize.reader`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from pipeline.config import config_to_dict
from pipeline.registry import ItemContext, ItemResult, Stage, register
from stages.compose.reader import (  # the residual training, shared with the compose stage
    PER_SKILL,
    PPOParams,
    ResidualItem,
    ResidualStage,
    StabilizeConfig,
    env_source,
    make_residual_env,
    train_item,
)

__all__ = ["Stabilize"]


@register
class Stabilize(ResidualStage, Stage):
    name = "stabilize"
    summary = "DexCompose's Task-A residual stabilizers with rsl-rl PPO, one per Task-A skill"
    config = StabilizeConfig
    inputs = ("decompose", "contacts", "held_states", "held_policy", "release")
    outputs = "residuals/<name>/: residual.pt, residual.json, curves.csv, tb/, summary.json"
    uses_cache = True
    # the residual environments and PPO it trains with (and what they import of primitives)
    code_paths = ("stages/compose", "stages/primitives")

    def plan(self, cfg: StabilizeConfig, upstream: Mapping, repo_root: Path) -> list[ResidualItem]:
        env = cfg.env.residual_env()
        return [
            ResidualItem(kind, a, None, env_source(kind, a, None, cfg.task_b, upstream, env))
            for kind in PER_SKILL
            if kind in cfg.kinds
            for a in cfg.task_a
        ]

    def ppo_of(self, cfg: StabilizeConfig, item: ResidualItem) -> PPOParams:
        return cfg.ppo

    def process(self, item: ResidualItem, ctx: ItemContext) -> ItemResult:
        recorded = config_to_dict(ctx.cfg.env)
        return train_item(item, ctx, ctx.cfg.ppo, recorded, make_residual_env)
