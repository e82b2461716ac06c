"""Mask selectors on the seed's pairs; the external chooser's bad inputs are one-line errors."""

from __future__ import annotations

import json
import math

import pytest

from stages.composite.selection import SelectorError, picks_by_pair, select_masks
from stages.release.config import SelectorConfig
from stages.release.masks import all_masks, mask_name
from stages.release.trials import MaskStats

FINGERS = ("ff", "mf", "rf", "lf", "th")
PAIRS = ["GraspBall/OpenDoor", "PickCan/OpenMicrowave"]


def _table() -> list[MaskStats]:
    """Every mask of two skills: retention 1 only for masks holding the thumb and >= 2 others;
    the thumb-index-middle hold 11001 retains best on GraspBall (the heuristic's pick)."""
    rows = []
    for skill in ("GraspBall", "PickCan"):
        for m in all_masks(5):
            name = mask_name(m)
            held = name.count("1")
            ret = 1.0 if name[4] == "1" and held >= 3 else 0.5
            if skill == "GraspBall" and name == "11001":
                ret = 1.0
            clean = 0.9 if name != "11001" else 1.0
            released = 5 - held
            rows.append(
                MaskStats(skill, name, 4, ret, clean, released, 4 * released, 1.0, math.nan)
            )
    return rows


def _choices(tmp_path, doc) -> str:
    path = tmp_path / "choices.json"
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return str(path)


GOOD = {"GraspBall/OpenDoor": "00111", "PickCan/OpenMicrowave": "00111"}


def test_each_selector_picks_per_pair(tmp_path):
    picks = select_masks(
        SelectorConfig(),
        ["heuristic", "task_aware", "external"],
        PAIRS,
        _table(),
        FINGERS,
        _choices(tmp_path, GOOD),
        tmp_path,
    )
    by = picks_by_pair(picks)
    assert by["GraspBall/OpenDoor"]["heuristic"] == "11001"  # highest retention, clean 1.0
    # task-aware: OpenDoor needs ff released, which 11001 holds
    assert by["GraspBall/OpenDoor"]["task_aware"][0] == "0"
    assert by["GraspBall/OpenDoor"]["external"] == "00111"
    assert [p.selector for p in picks] == ["heuristic"] * 2 + ["task_aware"] * 2 + ["external"] * 2


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ("{not json", "is not valid JSON"),
        (["00111"], "must map"),
        ({"GraspBall/OpenDoor": "00111"}, "has no entry for 'PickCan/OpenMicrowave'"),
        ({**GOOD, "GraspBall/Juggle": "00111"}, "names unknown pair 'GraspBall/Juggle'"),
        ({**GOOD, "PickCan/OpenMicrowave": "0011"}, "4 digits, but this hand has 5 fingers"),
        ({**GOOD, "PickCan/OpenMicrowave": "11110"}, "releases 1 finger"),
    ],
)
def test_bad_external_choices_are_one_line_errors(tmp_path, doc, match):
    path = _choices(tmp_path, doc)
    with pytest.raises(SelectorError, match=match) as err:
        select_masks(SelectorConfig(), ["external"], PAIRS, _table(), FINGERS, path, tmp_path)
    assert "\n" not in str(err.value)


def test_missing_file_unknown_selector_and_unknown_task_a(tmp_path):
    with pytest.raises(SelectorError, match="does not exist"):
        select_masks(
            SelectorConfig(), ["external"], PAIRS, _table(), FINGERS, "nope.json", tmp_path
        )
    with pytest.raises(SelectorError, match="unknown selector 'oracle'"):
        select_masks(SelectorConfig(), ["oracle"], PAIRS, _table(), FINGERS, "", tmp_path)
    with pytest.raises(SelectorError, match="no masks of its Task A"):
        select_masks(
            SelectorConfig(),
            ["heuristic"],
            ["PourMug/TurnOnSwitch"],
            _table(),
            FINGERS,
            "",
            tmp_path,
        )


def test_the_shipped_external_choices_cover_the_seed_pairs():
    from stages.composite.config import SEED_PAIRS, SelectorStudy
    from stages.release.selectors import ExternalSelector
    from tests.dvc_rules import REPO

    cfg = SelectorConfig(kind="external", choices_file=SelectorStudy().choices_file)
    ExternalSelector(cfg, REPO).validate(list(SEED_PAIRS), [mask_name(m) for m in all_masks(5)])
