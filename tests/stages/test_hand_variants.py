"""Hands other than the shipped ones through the stages, small counts: a hand whose thumb is
listed first (the thumb is a role the spec names, not the last finger), and a four-fingered
hand (dexforge_right without its little finger, built with MjSpec) through contacts,
synthesize, held_states and release (2^4 = 16 finger masks)."""

from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

import stages.release.stage  # noqa: F401  (registers the stages)
import stages.synthesize.stage  # noqa: F401
from pipeline.artifacts import read_manifest
from pipeline.runner import RunSpec, run_stage
from stages.contacts.table import read_contacts, to_numpy
from stages.held_states.seed_grasps import LAYOUTS, hand_layout
from stages.release.selectors import SelectorError
from stages.sim.hand_spec import load_hand_spec
from tests.settings import fast
from tests.stages.hand_variants import four_finger_hand, thumb_first_hand

REPO = Path(__file__).resolve().parents[2]


def _sections(hand: Path, modes=("grasp",)) -> dict:
    return {
        "decompose": {"objects": ["can_small"], "scales": []},
        "contacts": {
            "hand": str(hand),
            "modes": list(modes),
            "push_samples": 12,
            "grasp_samples": 16,
        },
        "synthesize": {
            "num_shards": 1,
            "configs_per_object": 4,
            "chunk_size": 2,
            "mcap_episodes": 0,
        },
        "held_states": {
            "skills": ["PickCan"],
            "grasp_source": "ik_seed",
            "max_attempts": 4,
            "mcap_samples": 0,
        },
        "release": {
            "held_source": "ik",
            "skills": ["PickCan"],
            "task_b": ["OpenDoor"],
            "trials_per_mask": 1,
            "mcap_samples": 0,
            "trial": {"horizon_seconds": 0.1, "settle_seconds": 0.05},
            # the shipped chooser's answers are masks of the 5-finger hand: another hand needs
            # its own (its prompts) or a selector that reads the table
            "selector": {"kind": "heuristic"},
        },
    }


def _held(data: Path) -> list[dict]:
    (shard,) = sorted((data / "held_states").glob("shard-*"))
    return pq.read_table(shard / "attempts.parquet").to_pylist()


def test_seed_layouts_follow_the_named_thumb(tmp_path):
    """The IK seed layouts give the thumb's place to the finger the spec names as thumb."""
    first = load_hand_spec(thumb_first_hand(tmp_path))
    four = load_hand_spec(four_finger_hand(tmp_path))
    can = LAYOUTS["can"]
    assert hand_layout(can, first).azimuth == (can.azimuth[4], *can.azimuth[:4])
    assert hand_layout(can, first).side[0] == -1.0  # the thumb's side of a lying stick
    # three fingers besides the thumb: spread over the layout's first-to-little finger span,
    # so that they straddle the thumb's opposite (0.9, 0, -0.9 on the can, not 0.9, 0.3, -0.3)
    assert hand_layout(can, four).azimuth == pytest.approx((0.9, 0.0, -0.9, can.azimuth[4]))
    assert hand_layout(can, four).weight == (*can.weight[:3], can.weight[4])
    assert hand_layout(can, load_hand_spec("dexforge_right")).azimuth == can.azimuth


def test_a_spec_overrides_a_seed_layout_per_finger(tmp_path):
    """``seeds.<layout>`` replaces the layout's values in the spec's finger order (after the
    role mapping); a layout name the seeds do not know is a one-line error."""
    path = thumb_first_hand(tmp_path)
    raw = yaml.safe_load(path.read_text())
    raw["seeds"] = {"can": {"height": [0.6, 0.1, 0.2, 0.3, 0.4]}}
    path.write_text(yaml.safe_dump(raw))
    spec = load_hand_spec(path)
    can = hand_layout(LAYOUTS["can"], spec, "can")
    assert can.height == (0.6, 0.1, 0.2, 0.3, 0.4) and can.azimuth[0] == LAYOUTS["can"].azimuth[4]
    assert hand_layout(LAYOUTS["can"], spec, "sphere").height[0] == LAYOUTS["can"].height[4]
    raw["seeds"] = {"bowl": {"height": [0.5] * 5}}
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match="seeds.bowl is not a seed layout; layouts: ") as err:
        hand_layout(LAYOUTS["can"], load_hand_spec(path), "can")
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_a_thumb_first_hand_grasps_and_holds_with_its_thumb(tmp_path):
    """The thumb listed first: contacts' grasps oppose it to the fingers (sampler, IK columns
    in the model's joint order, acceptance), and held_states' IK seeds put it where the layout
    puts the thumb, so the hand lifts the can."""
    hand = thumb_first_hand(tmp_path)
    data = tmp_path / "data"
    for stage in ("decompose", "contacts", "held_states"):
        run_stage(RunSpec(stage, fast(_sections(hand)), data, REPO))
    table = read_contacts(sorted((data / "contacts").glob("shard-*")))
    contact = to_numpy(table, "in_contact")
    assert len(contact) >= 8  # thumb listed last: 12/16 on these settings
    # every grasp has the thumb (listed first) and at least one opposing finger on the can
    assert contact[:, 0].all() and contact[:, 1:].any(axis=1).all()
    normal = to_numpy(table, "contact_normal_obj")
    for n, c in zip(normal, contact, strict=True):
        assert n[0] @ n[1:][c[1:]].mean(axis=0) < 0  # the thumb's normal opposes the fingers'
    rows = _held(data)
    assert sum(r["stored"] for r in rows) >= 1, rows


@pytest.mark.slow
def test_a_four_finger_hand_runs_every_simulating_stage(tmp_path):
    """Every stage runs on a four-fingered hand: 4-finger contacts tables, synthesize, held
    states, and release over its 2^4 = 16 finger masks (PickCan's can seeds spread the three
    fingers over the layout's span: 8 of 16 seeds held, against 0 of 16 before, and release
    planned 32 masks' trials for any hand before, failing at mask 16)."""
    hand = four_finger_hand(tmp_path)
    data = tmp_path / "data"
    sections = fast(_sections(hand, modes=("push", "grasp")))
    for stage in ("decompose", "contacts", "synthesize", "held_states"):
        run_stage(RunSpec(stage, sections, data, REPO))
    table = read_contacts(sorted((data / "contacts").glob("shard-*")))
    assert to_numpy(table, "in_contact").shape[1] == 4 and table.num_rows > 0
    (syn,) = sorted((data / "synthesize").glob("shard-*"))
    assert read_manifest(syn)["counts"]["configs"] == 4
    assert sum(r["stored"] for r in _held(data)) >= 1
    shipped = {**sections, "release": {**sections["release"], "selector": {"kind": "external"}}}
    with pytest.raises(SelectorError, match="5 digits, but this hand has 4 fingers"):
        run_stage(RunSpec("release", shipped, data, REPO))
    run_stage(RunSpec("release", sections, data, REPO))
    masks = set()
    for path in sorted((data / "release").glob("shard-*/trials.parquet")):
        masks |= {r["mask"] for r in pq.read_table(path).to_pylist()}
    assert len(masks) == 16, sorted(masks)  # release tries every one of the 2^4 masks
