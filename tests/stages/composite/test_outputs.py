"""The stage's outputs from hand-built records: tables, metrics, targets, shard independence."""

from __future__ import annotations

import csv
import io
import json

from stages.composite.methods import METHODS
from stages.composite.outputs import compute, csv_text, headline, write_outputs
from tests.stages.composite.records import rec

PAIRS = ["GraspBall/OpenDoor", "PickCan/TurnOnSwitch"]
ALONE = {"GraspBall": 1.0, "OpenDoor": 1.0, "PickCan": 1.0, "TurnOnSwitch": 0.5}
SETTINGS = {
    "seeds": 1,
    "rollouts_per_seed": 4,
    "methods": list(METHODS),
    "selector_methods": ["decomp"],
    "training": "one seed",
}
#: successes out of 4 per pair for each row, in ORDERING order and then the ablations
WINS = {
    "frozen": 0,
    "decomp": 1,
    "fullres": 2,
    "ours_zs": 3,
    "ours": 4,
    "no_finger": 2,
    "no_task_a": 0,
    "no_mask": 2,
    "no_trans": 3,
}


def _records():
    out = []
    for m, wins in WINS.items():
        for p in PAIRS:
            for k in range(4):
                ok = k < wins
                out.append(rec(p, m, kept=ok or k % 2 == 0, b=ok, selector="release", mask="00111"))
    for sel, mask, wins in (("heuristic", "00101", 1), ("external", "00111", 3)):
        for k in range(4):
            out.append(
                rec(PAIRS[0], "decomp", b=k < wins, selector=sel, mask=mask, mask_retention=1.0)
            )
    return out


def test_compute_rows_targets_and_selectors():
    m = compute(_records(), ALONE, SETTINGS)
    assert m["pairs"] == PAIRS
    assert list(m["rows"]) == list(METHODS)
    assert m["rows"]["ours"]["mean"]["success_rate"] == 1.0
    assert m["rows"]["decomp"]["mean"]["success_rate"] == 0.25
    assert m["targets"]["ours_at_least_80pct"] is True
    assert m["targets"]["ordering_frozen_decomp_fullres_ourszs_ours"] is True
    assert m["targets"]["no_task_a_collapses"] is True
    # B side of Ours on PickCan/TurnOnSwitch: 4/4 done over 0.5 alone
    assert m["preservation"]["methods"]["ours"]["pairs"]["PickCan/TurnOnSwitch"]["b"] == 2.0
    sel = m["selectors"]
    assert [r["selector"] for r in sel["rows"]] == ["heuristic", "external"]
    assert sel["means"]["external"]["decomp"]["success_rate"] == 0.75
    # the selector rollouts stay out of the main rows
    assert m["rows"]["decomp"]["mean"]["rollouts"] == 8


def test_ordering_target_fails_when_a_row_is_out_of_order():
    records = [r for r in _records() if r["method"] != "fullres"]
    for p in PAIRS:
        records += [rec(p, "fullres", selector="release", mask="00111") for _ in range(4)]
    m = compute(records, ALONE, SETTINGS)
    assert m["targets"]["ordering_frozen_decomp_fullres_ourszs_ours"] is False


def test_outputs_are_written(tmp_path):
    records = _records()
    m = compute(records, ALONE, SETTINGS)
    write_outputs(m, records, tmp_path)
    table = (tmp_path / "table.md").read_text()
    assert "| Ours | 100.0 [" in table
    assert "8 rollouts per pair" not in table and "4 rollouts per pair and row" in table
    assert "## Mask selectors" in table and "| GraspBall/OpenDoor | external | 00111 |" in table
    rows = list(csv.DictReader(io.StringIO((tmp_path / "rollouts.csv").read_text())))
    assert len(rows) == len(records)
    plot = list(csv.DictReader(io.StringIO((tmp_path / "plots" / "success.csv").read_text())))
    assert {"method": "Ours", "pair": "mean", "success_rate": "1.0"} in plot
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["rows"]["ours"]["mean"]["success_rate"] == 1.0
    h = headline(m)
    assert h["ours"]["success_rate"] == 1.0 and h["selectors"]["heuristic"]["decomp"] == 0.25


def test_csv_text_takes_the_union_of_columns():
    text = csv_text([{"a": 1}, {"a": 2, "b": 3}])
    assert text.splitlines() == ["a,b", "1,", "2,3"]
