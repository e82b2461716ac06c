"""The runtime's slot loop: the fill hook, the step hook, the record."""

import numpy as np
import pytest

from stages.compose.slots import RECORD_FIELDS, HeldSlots, Slot, row_method
from stages.held.states import restore_state
from stages.primitives.config import PrimitivesConfig
from stages.primitives.reader import SkillItem, make_env
from stages.primitives.skill import SkillError
from tests.stages.compose.cenv_fixtures import compose_inputs, world  # noqa: F401
from tests.stages.compose.test_runtime import _random_policy


def test_a_row_without_its_residual_is_refused():
    with pytest.raises(SkillError, match="method Ours needs a Task-A stabilizer"):
        row_method("Ours", None, object())
    with pytest.raises(SkillError, match="method Ours needs a Task-B residual"):
        row_method("Ours", object(), None)
    assert row_method("Decomp.", None, None).name == "Decomp."


@pytest.mark.slow
def test_fill_and_step_hooks_see_every_rollout_and_step(world):  # noqa: F811
    """Slots filled from the library's held states (rollout 3 an init failure recorded by the
    fill hook): each finished slot is refilled, every rollout gets one record, and the step
    hook sees each rollout's transition and concurrent steps as its record counts them."""
    pair = world._replace(policy_b=_random_policy("PushButton", 33))
    cfg = PrimitivesConfig()
    item = SkillItem(pair.task_a, pair.scene_cfg, pair.object_dir, pair.library.reference)
    skill = make_env(cfg, item)
    steps: dict[int, list[str]] = {}

    def on_step(rows, phase, acts):
        assert acts.shape == (len(rows), len(run.pool.m_a))
        for i in rows:
            steps.setdefault(run.slots[i].g, []).append(phase)

    m = row_method("Decomp.", None, None)
    run = HeldSlots(
        pair, m, 2, 3, cfg.env.control_dt, transition_steps=4, task_b_max_steps=6, on_step=on_step
    )
    queue = [4, 3, 2, 1, 0]
    filled = []

    def fill(i):
        while queue:
            g = queue.pop()
            filled.append((i, g))
            s = Slot(g, "", a_steps=7, seed_b=11 + g, seed_pose=5 + g)
            if g == 3:
                run.records[g] = run.record(s, "init_fail")
                continue
            lib, k = pair.library, g % pair.library.size
            restore_state(skill.scene.model, skill.data, lib.state[k], lib.fingerprint)
            run.slots[i] = s
            run.hold(i, skill.data, lib.reference[k])
            return

    records = run.run(fill)
    assert sorted(records) == [0, 1, 2, 3, 4]
    assert [g for _, g in filled] == [0, 1, 2, 3, 4]
    assert {i for i, _ in filled[:2]} == {0, 1}  # two slots at the start, then refills
    assert all(s is None for s in run.slots)
    for g, r in records.items():
        assert tuple(r) == RECORD_FIELDS and r["rollout"] == g and r["seed"] == 3
        assert r["steps"] == 7 + r["transition_steps"] + r["task_b_steps"]
        if g == 3:
            assert r["failure_mode"] == "init_fail" and not r["init_ok"] and g not in steps
            continue
        assert r["init_ok"]
        seen = steps[g]
        assert seen == ["transition"] * r["transition_steps"] + ["concurrent"] * r["task_b_steps"]
        if r["transition_ok"]:
            assert r["transition_steps"] == 4 and 0 < r["task_b_steps"] <= 6
        assert 0.0 <= r["retained_fraction"] <= 1.0
        assert np.isfinite(r["max_displacement"])
