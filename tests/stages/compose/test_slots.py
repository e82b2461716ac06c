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


@pytest.mark.slow
@pytest.mark.parametrize("row", ["Decomp.", "Frozen"])
def test_task_b_policy_reads_its_own_targets_on_preserved_joints(world, row):  # noqa: F811
    """With ``task_b_view="commanded"`` the frozen Task-B policy of a masked row reads the open
    pose and then its own last (clipped) targets on the preserved joints, and the measured
    state everywhere else; a row where Task B writes every joint reads the measured state."""
    pair = world._replace(policy_b=_random_policy("PushButton", 33))
    cfg = PrimitivesConfig()
    item = SkillItem(pair.task_a, pair.scene_cfg, pair.object_dir, pair.library.reference)
    skill = make_env(cfg, item)
    run = HeldSlots(
        pair,
        row_method(row, None, None),
        1,
        3,
        cfg.env.control_dt,
        transition_steps=3,
        task_b_max_steps=5,
        task_b_view="commanded",
    )
    pool, act = run.pool, run.pol_b.act
    pres = 6 + pool.preserved
    seen, sent = [], []

    def spy(hist, rows):
        seen.append(np.array(hist[0, -1]))
        out = act(hist, rows)
        sent.append(np.array(out[0]))
        return out

    run.pol_b.act = spy
    measured = []
    run.on_step = lambda rows, phase, acts: (
        phase == "concurrent" and measured.append(np.array(pool.datas[0].qpos))
    )
    done = []

    def fill(i):
        if not done:
            done.append(i)
            lib = pair.library
            restore_state(skill.scene.model, skill.data, lib.state[0], lib.fingerprint)
            run.slots[i] = Slot(0, "", a_steps=1, seed_b=11, seed_pose=5)
            run.hold(i, skill.data, lib.reference[0])

    rec = run.run(fill)[0]
    assert rec["transition_ok"] and len(seen) >= 3
    fingers = pool.cs.scene.finger_qpos_adr
    for k in range(1, len(seen)):
        q = measured[k - 1][fingers]  # the state this observation was taken in
        if row == "Frozen":
            np.testing.assert_allclose(seen[k][6:28], q)
            continue
        np.testing.assert_array_equal(
            seen[k][pres], np.clip(sent[k - 1][pres], pool.lo[pres], pool.hi[pres])
        )
        own = 6 + pool.released
        np.testing.assert_allclose(seen[k][own], q[pool.released])
    if row == "Decomp.":
        np.testing.assert_array_equal(seen[0][pres], pool.open_q[pool.preserved])
