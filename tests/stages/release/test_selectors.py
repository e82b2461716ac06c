"""Mask expansion and the three selectors on hand-made statistics tables."""

import json
from pathlib import Path

import numpy as np
import pytest

from stages.release.config import TASK_B, SelectorConfig
from stages.release.masks import MaskError, all_masks, expand_mask, mask_name, parse_mask
from stages.release.selectors import SelectorError, make_selector, render_prompt
from stages.release.trials import MaskStats
from stages.sim.hand_spec import load_hand_spec

REPO = Path(__file__).resolve().parents[3]

FINGERS = ("ff", "mf", "rf", "lf", "th")
JOINTS = (4, 4, 4, 5, 5)


def table(retention: dict[str, float], clean: float = 1.0) -> list[MaskStats]:
    out = []
    for m in all_masks():
        name = mask_name(m)
        released = [i for i, c in enumerate(name) if c == "0"]
        out.append(
            MaskStats(
                "GraspBall",
                name,
                4,
                retention.get(name, 0.0),
                clean,
                len(released),
                sum(JOINTS[i] for i in released),
                1.0,
            )
        )
    return out


def test_every_mask_expands_to_exclusive_ownership_with_wrist_on_task_b():
    hand = load_hand_spec("dexforge_right")
    layout = hand.action_layout()
    for m in all_masks():
        a, b = expand_mask(hand, m)
        assert a.shape == (28,) and np.all(a ^ b) and b[:6].all()
        for finger, keep in zip(hand.fingers, m, strict=True):
            idx = hand.finger_action_indices(finger.name)
            assert np.all(a[idx] == keep) and np.all(b[idx] != keep)
            assert all(layout[i] in finger.joints for i in idx)
    assert len(all_masks()) == 32 and len({mask_name(m) for m in all_masks()}) == 32
    assert np.array_equal(parse_mask("10001"), [True, False, False, False, True])
    for bad in ("1000", "10002", 10001):
        with pytest.raises(MaskError, match="5 digits"):
            parse_mask(bad)


def test_heuristic_maximises_retention_releasing_at_least_two():
    cfg = SelectorConfig(kind="heuristic")
    # 11110 releases only the thumb: best retention but not allowed
    t = table({"11111": 1.0, "11110": 0.95, "00111": 0.9, "01011": 0.9, "10011": 0.5})
    pick = make_selector(cfg, FINGERS).select("GraspBall", "OpenDoor", t)
    # two masks tie at 0.9 with equal clean release and released count: the smaller name wins
    assert pick.mask == "00111" and pick.score == 0.9
    t = table({"00111": 0.9, "01011": 0.9})
    t = [s._replace(clean_release=0.5) if s.mask == "00111" else s for s in t]
    assert make_selector(cfg, FINGERS).select("GraspBall", "OpenDoor", t).mask == "01011"
    strict = SelectorConfig(kind="heuristic", min_released=5)
    assert make_selector(strict, FINGERS).select("GraspBall", "OpenDoor", t).mask == "00000"


def test_task_aware_prefers_masks_that_free_the_fingers_task_b_needs():
    cfg = SelectorConfig(kind="task_aware")
    t = table({"00111": 0.9, "10011": 0.9, "11100": 0.95})
    selector = make_selector(cfg, FINGERS)
    assert selector.select("GraspBall", "PushButton", t).mask[0] == "0"  # index finger released
    low = SelectorConfig(kind="task_aware", min_retention=0.99)
    pick = make_selector(low, FINGERS).select("GraspBall", "PushButton", t)
    assert "no mask retains" in pick.why
    with pytest.raises(SelectorError, match="unknown finger"):
        make_selector(
            SelectorConfig(kind="task_aware", task_b_needs={"OpenDoor": ("pinky",)}), FINGERS
        )


def test_external_reads_a_choice_file_and_refuses_malformed_ones(tmp_path):
    t = table({"00111": 0.9})
    prompt = render_prompt(
        "GraspBall", "hold a ball", "OpenDoor", t, FINGERS, {"OpenDoor": ("ff",)}
    )
    assert "| 00111 | 0.90 |" in prompt and '"GraspBall/OpenDoor"' in prompt
    choice = tmp_path / "choice.json"
    choice.write_text(json.dumps({"GraspBall/OpenDoor": "00111"}))
    cfg = SelectorConfig(kind="external", choices_file=str(choice))
    assert make_selector(cfg, FINGERS, tmp_path).select("GraspBall", "OpenDoor", t).mask == "00111"
    with pytest.raises(SelectorError, match="no entry for 'GraspBall/PushButton'"):
        make_selector(cfg, FINGERS, tmp_path).select("GraspBall", "PushButton", t)
    for text, match in (
        ("{not json", "not valid JSON"),
        ('["00111"]', "must map"),
        ('{"GraspBall/OpenDoor": "0011"}', "4 digits, but this hand has 5 fingers"),
    ):
        choice.write_text(text)
        with pytest.raises(SelectorError, match=match):
            make_selector(cfg, FINGERS, tmp_path).select("GraspBall", "OpenDoor", t)
    with pytest.raises(SelectorError, match="needs selector.choices_file"):
        make_selector(SelectorConfig(kind="external", choices_file=""), FINGERS)
    # the default file is the shipped chooser's answers: every pair, each mask releasing two
    shipped = make_selector(SelectorConfig(kind="external"), FINGERS, REPO)
    pairs = [f"{a}/{b}" for a in ("GraspBall", "PickStick", "PickCan", "PourMug") for b in TASK_B]
    assert sorted(shipped.choices) == sorted(pairs)
    shipped.validate(pairs, sorted(set(shipped.choices.values())))
    with pytest.raises(SelectorError, match="does not exist"):
        make_selector(SelectorConfig(kind="external", choices_file="nope.json"), FINGERS, tmp_path)


def test_external_choices_are_checked_against_the_candidates_and_min_released(tmp_path):
    """Issue 25 #5: a choice of 11111 released nothing and unknown pair names were ignored."""
    t = table({"00111": 0.9, "11111": 1.0})
    candidates = [s.mask for s in t]
    pairs = ["GraspBall/OpenDoor", "GraspBall/PushButton"]
    choice = tmp_path / "choice.json"
    cfg = SelectorConfig(kind="external", choices_file=str(choice), min_released=2)

    def write(doc):
        choice.write_text(json.dumps(doc))
        return make_selector(cfg, FINGERS, tmp_path)

    good = {"GraspBall/OpenDoor": "00111", "GraspBall/PushButton": "01011"}
    write(good).validate(pairs, candidates)  # a valid file passes
    # an entry for a known pair this run does not test is allowed
    write({**good, "PourMug/OpenDoor": "00011"}).validate(pairs, candidates)
    keeps_all = write({**good, "GraspBall/OpenDoor": "11111"})
    for check in (
        lambda: keeps_all.validate(pairs, candidates),
        lambda: keeps_all.select("GraspBall", "OpenDoor", t),
    ):
        with pytest.raises(SelectorError, match=r"'11111'.*releases 0 finger.*min_released is 2"):
            check()
    with pytest.raises(SelectorError, match=r"picks '10111'.*releases 1 finger"):
        write({**good, "GraspBall/PushButton": "10111"}).validate(pairs, candidates)
    typo = write({**good, "GraspBall/OpenDor": "00111"})
    with pytest.raises(
        SelectorError,
        match=r"unknown pair 'GraspBall/OpenDor'; valid pairs of this run: "
        r"\['GraspBall/OpenDoor', 'GraspBall/PushButton'\]",
    ):
        typo.validate(pairs, candidates)
    with pytest.raises(SelectorError, match="no entry for 'GraspBall/PushButton'"):
        write({"GraspBall/OpenDoor": "00111"}).validate(pairs, candidates)
    with pytest.raises(SelectorError, match="was not tested"):
        write(good).validate(pairs, [m for m in candidates if m != "00111"])
    # the errors are one-line errors of the CLI (DexforgeError), not tracebacks
    from pipeline.errors import DexforgeError

    assert issubclass(SelectorError, DexforgeError)


def test_the_default_needs_and_descriptions_follow_the_task_b_primitives():
    # the hook skills' needed fingers are the scripted expert's hook, the press skills' its
    # pointing finger; a prompt tells the chooser what Task B does with the fingers it gets
    from stages.primitives.task_b import EXPERTS
    from stages.primitives.task_b_experts import _HOOK_FINGERS, HookExpert, PressExpert

    needs = SelectorConfig().task_b_needs
    assert set(needs) == set(TASK_B) == set(EXPERTS)
    for task_b, expert in EXPERTS.items():
        if issubclass(expert, HookExpert):
            assert needs[task_b] == _HOOK_FINGERS
            assert "hook" in TASK_B[task_b] and "little finger curled away" in TASK_B[task_b]
        else:
            assert issubclass(expert, PressExpert) and needs[task_b] == ("ff",)
            assert "index fingertip" in TASK_B[task_b]
    t = table({"00111": 0.9})
    prompt = render_prompt("GraspBall", "hold a ball", "OpenMicrowave", t, FINGERS, needs)
    assert TASK_B["OpenMicrowave"] in prompt and "need: ff, mf, rf." in prompt
