"""The primitives artifact as other stages read it (the primitives stage's public reader).

A primitives shard holds the frozen base policy of each of its skills under
``policies/<skill>/`` (:func:`stages.primitives.policy.load_policy`), the demonstrations as a
LeRobot v3.0 dataset and ``evaluation.parquet``. :func:`policy_dirs` finds every skill's policy
over the shards; composition loads one with :func:`load_base_policy`. A stage that rolls a
policy out (held_policy) builds the skill's environment as this stage does with
:func:`make_env` (a :class:`SkillItem` and the artifact's config) and runs an episode with
:func:`policy_episode`. :func:`standalone_success` gives each skill's standalone evaluation
(successes and episodes per controller) from ``evaluation.parquet``; the composite evaluation
also batches the frozen policies (:class:`BatchedFlowPolicy`), reads Task B's time limits
(:data:`SKILL_FIXTURES`) and the stage's Wilson interval (:func:`wilson`) from here; the
composite environment (stages.compose) builds Task B's fixture from its spec
(:func:`fixture_spec`, :class:`FixtureSpec`) and starts Task B at :data:`START_WRIST`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pyarrow.parquet as pq

from stages.primitives.build import POLICIES_DIR, SkillItem, make_env, object_dir_of
from stages.primitives.demos import policy_episode, wilson
from stages.primitives.fixtures import FixtureSpec, fixture_spec
from stages.primitives.policy import BatchedFlowPolicy, FlowSkillPolicy, load_policy
from stages.primitives.skill import SkillError
from stages.primitives.task_b import SKILL_FIXTURES
from stages.primitives.task_b_env import START_WRIST

__all__ = [
    "SKILL_FIXTURES",
    "START_WRIST",
    "BatchedFlowPolicy",
    "FixtureSpec",
    "FlowSkillPolicy",
    "SkillError",
    "fixture_spec",
    "wilson",
    "SkillItem",
    "load_base_policy",
    "make_env",
    "object_dir_of",
    "policy_dirs",
    "policy_episode",
    "standalone_success",
]


def policy_dirs(shard_dirs: Sequence[Path]) -> dict[str, Path]:
    """Skill name -> its policy checkpoint directory, over the shards in shard order."""
    out: dict[str, Path] = {}
    for d in shard_dirs:
        root = Path(d) / POLICIES_DIR
        if root.is_dir():
            for p in sorted(root.iterdir()):
                if p.is_dir():
                    out[p.name] = p
    return out


def load_base_policy(shard_dirs: Sequence[Path], skill: str) -> FlowSkillPolicy:
    """The frozen base policy of ``skill``.

    Raises:
        SkillError: the artifact has no policy of that skill (names the ones it has), or the
            checkpoint is corrupt.
    """
    dirs = policy_dirs(shard_dirs)
    if skill not in dirs:
        raise SkillError(f"no base policy of skill {skill!r}; the artifact has: {sorted(dirs)}")
    return load_policy(dirs[skill])


def standalone_success(
    shard_dirs: Sequence[Path], controller: str = "policy"
) -> dict[str, tuple[int, int]]:
    """Skill -> (successes, episodes) of its standalone evaluation by ``controller`` (``policy``:
    the frozen base policy; ``expert``), over the shards' ``evaluation.parquet``.

    Raises:
        SkillError: a shard without its evaluation table.
    """
    out: dict[str, tuple[int, int]] = {}
    for d in shard_dirs:
        path = Path(d) / "evaluation.parquet"
        if not path.is_file():
            raise SkillError(f"primitives shard {str(d)!r} has no evaluation.parquet")
        for r in pq.read_table(path).to_pylist():
            if r["controller"] != controller:
                continue
            k, n = out.get(r["skill"], (0, 0))
            out[r["skill"]] = (k + int(bool(r["success"])), n + 1)
    return out
