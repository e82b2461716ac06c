"""A stored Task-B base policy on the primitives stage's locked evaluation episodes (issue 28):
how a policy trained without ``primitives.lock`` does where the stage now also evaluates.

The episodes are the stage's own (:func:`stages.primitives.build.eval_locks`, streams
``EVAL_LOCKED`` and ``LOCK_EVAL`` of ``--seed``, curl ``--curl``), so the figure stands beside a
stage run's ``policy_locked`` row of the same seed and count.

Usage::

    python -m benchmarks.primitive_locked \\
        --policy /tmp/study28/data/primitives/shard-00006/policies/OpenMicrowave \\
        --episodes 64 --seed 100
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from pipeline.config import ConfigError, build_config  # noqa: E402
from stages.primitives.build import (  # noqa: E402
    SkillItem,
    eval_locked_rng,
    eval_locks,
    make_env,
    with_lock,
)
from stages.primitives.config import PrimitivesConfig  # noqa: E402
from stages.primitives.demos import policy_episode  # noqa: E402
from stages.primitives.policy import load_policy  # noqa: E402
from stages.primitives.registry import TASK_B, expert_class  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, required=True, help="a stored policy directory")
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--seed", type=int, default=100, help="primitives.seed (100: validation)")
    ap.add_argument("--curl", type=float, default=0.8, help="primitives.lock.curl")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    if not (a.policy / "model.pt").is_file():
        sys.exit(f"{a.policy}: no model.pt; --policy is a stored policy directory")
    policy = load_policy(a.policy)
    skill = policy.skill
    if skill not in TASK_B:
        sys.exit(f"{a.policy}: skill {skill!r} is not a Task-B skill; valid: {', '.join(TASK_B)}")
    if a.episodes < 1:
        sys.exit(f"--episodes must be >= 1, got {a.episodes}")
    try:
        cfg = build_config(
            PrimitivesConfig,
            {
                "eval_episodes": a.episodes,
                "seed": a.seed,
                "lock": {"skills": [skill], "curl": a.curl},
            },
            "primitives",
        )
    except ConfigError as e:  # --seed or --curl out of range: the config's own one-line error
        sys.exit(f"{e} (from --seed / --curl)")
    env = make_env(cfg, SkillItem(skill, None, ""))
    out = collections.Counter()
    for k, lock in enumerate(eval_locks(cfg, env, expert_class(skill)(), skill)):
        rng = eval_locked_rng(cfg, skill, k)
        e = with_lock(env, lock, lambda rng=rng: policy_episode(env, policy, rng))
        out[e.failure_reason or "success"] += 1
    rest = " ".join(f"{k}={v}" for k, v in sorted(out.items()) if k != "success")
    print(f"{skill} {a.policy}: {out['success']}/{a.episodes} on locked episodes ({rest or '-'})")


if __name__ == "__main__":
    main()
