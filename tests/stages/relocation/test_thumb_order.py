"""The thumb is the finger the hand spec names, wherever it is listed (issue 26): the pinch
check, the pinch fitter, the carry placement, the evaluation's pinch grades and the train
reader's pinch filter decide the same on a hand whose fingers are listed in another order (the
thumb first) as on dexforge_right (thumb last), and run on a four-fingered hand."""

import math

import numpy as np
import pytest
import yaml

from pipeline.config import build_config
from stages.contacts.config import ContactsConfig
from stages.contacts.reader import ContactsTableError
from stages.contacts.table import write_contacts
from stages.decompose.reader import object_dirs
from stages.evaluate.policies import _carry_ready, _rim_clear
from stages.relocation.carry import grasp_placement, pinch_axis, wrist_turn_feasible
from stages.relocation.contact import ContactConfig, planar_yaw
from stages.relocation.pinch import PinchFitter
from stages.relocation.placement import PadProjector
from stages.sim.scene_config import scene_from_config
from stages.train.reader import contacts_thumb, grasp_configs
from tests.stages.hand_variants import four_finger_hand, thumb_first_hand
from tests.stages.relocation.pinch import SECS, pinch_artifacts

FIRST = ("th", "ff", "mf", "rf", "lf")  # thumb_first_hand's finger order


def _cfg(contact, normals, pose=(0, 0, 0, 1.0, 0, 0, 0)) -> ContactConfig:
    n = len(contact)
    return ContactConfig(0, "o", np.zeros(6 + 4 * n), np.array(pose, float),
                         np.array(contact, bool), np.asarray(normals, float))  # fmt: skip


def test_pinch_axis_uses_the_thumb_it_is_given():
    """The same contacts listed thumb-last and thumb-first give the same push direction; read
    with the thumb taken to be the last pad, the thumb-first listing points elsewhere."""
    rng = np.random.default_rng(3)
    normals = rng.normal(size=(5, 3))
    normals[4] = (1.0, 0.2, 0.0)  # the thumb on the +x side
    pose = (0, 0, 0, math.cos(0.3), 0, 0, math.sin(0.3))
    last = _cfg([1, 1, 0, 1, 1], normals, pose)
    order = [4, 0, 1, 2, 3]  # thumb first
    first = _cfg(last.in_contact[order], normals[order], pose)
    assert pinch_axis(first, 0) == pytest.approx(pinch_axis(last, 4), abs=1e-12)
    assert abs(pinch_axis(first, 4) - pinch_axis(last, 4)) > 0.1  # the old thumb-is-last bug
    # four fingers (no little finger), the thumb third
    four = [0, 1, 4, 3]
    three = _cfg(last.in_contact[four], normals[four], pose)
    without = _cfg(np.r_[last.in_contact[[0, 1]], False, last.in_contact[[3, 4]]], normals, pose)
    assert pinch_axis(three, 2) == pytest.approx(pinch_axis(without, 4), abs=1e-12)


def _shard(folder, hand: str, fingers, contact, modes):
    """A contacts shard of ``len(contact)`` rows (zeros but the given contacts and modes)."""
    n, f = len(contact), len(fingers)
    folder.mkdir(parents=True)
    rows = {
        "config_id": np.arange(n),
        "object_id": np.array(["o"] * n),
        "mode": np.array(modes),
        "hand_q": np.zeros((n, 28)),
        "finger_q": np.zeros((n, 22)),
        "object_pose": np.tile([0, 0, 0, 1.0, 0, 0, 0], (n, 1)),
        "in_contact": np.array(contact, bool),
        "contact_point_obj": np.zeros((n, f, 3)),
        "contact_normal_obj": np.zeros((n, f, 3)),
        "surface_distance": np.zeros((n, f)),
        "pad_uv": np.zeros((n, f, 2)),
        "residual": np.zeros(n),
        "iterations": np.zeros(n, np.int32),
        "max_depth": np.zeros(n),
        "closure_quality": np.zeros(n),
    }
    meta = {"n_action": 28, "n_joints": 22, "fingers": list(fingers), "scene": {"hand": hand}}
    write_contacts(folder, rows, meta)
    return folder


def test_grasp_configs_keep_the_pinches_of_the_artifacts_thumb(tmp_path):
    """A thumb-first hand's artifact: rows with its thumb (pad 0) and a finger are pinches, a
    row with the little finger (the last pad) and a finger is none; by default the thumb is
    that of the hand the artifact's meta names; a meta whose fingers are not that hand's is a
    one-line error."""
    hand = str(thumb_first_hand(tmp_path))
    contact = [[1, 1, 0, 0, 0], [0, 1, 0, 0, 1], [1, 1, 0, 0, 0], [1, 0, 0, 0, 0]]
    modes = ["grasp", "grasp", "push", "grasp"]
    shard = _shard(tmp_path / "c" / "shard-00000", hand, FIRST, contact, modes)
    assert contacts_thumb([shard]) == 0
    assert [c.config_id for c in grasp_configs([shard])] == [0]
    assert [c.config_id for c in grasp_configs([shard], thumb=0)] == [0]
    assert [c.config_id for c in grasp_configs([shard], thumb=4)] == [1]  # thumb taken last
    last = ("ff", "mf", "rf", "lf", "th")
    bad = _shard(tmp_path / "d" / "shard-00000", hand, last, contact, modes)
    with pytest.raises(ContactsTableError, match="pass thumb=") as err:
        grasp_configs([bad])
    assert "\n" not in str(err.value)
    assert [c.config_id for c in grasp_configs([bad], thumb=4)] == [1]


# -- the real can's pinches on reordered and four-fingered hands ---------------------------


def _four_thumb_first(folder):
    """The four-fingered hand with its thumb listed first (th, ff, mf, rf)."""
    path = four_finger_hand(folder)
    raw = yaml.safe_load(path.read_text())
    raw["name"] = "four_thumb_first"
    raw["fingers"] = raw["fingers"][3:] + raw["fingers"][:3]
    out = folder / "four_thumb_first.yaml"
    out.write_text(yaml.safe_dump(raw))
    return out


class _Hand:
    """A hand's scene, pad projector and pinch fitter on the can, and the maps from
    dexforge_right's hand vectors (by joint name) and pads (by finger name) onto its own."""

    def __init__(self, contacts: dict, xml, base=None, hand=None):
        cfg = build_config(ContactsConfig, {**contacts, **({"hand": hand} if hand else {})}, "c")
        self.scene = scene_from_config(cfg, xml)
        self.proj = PadProjector(self.scene, xml)
        self.fitter = PinchFitter(self.proj)
        spec = self.scene.hand
        base = base or spec
        names = list(base.action_layout())
        self.joints = np.array([names.index(n) for n in spec.action_layout()])
        self.pads = np.array([base.finger_index(f) for f in spec.finger_names])
        self.names = spec.finger_names

    def hand(self, base_hand: np.ndarray) -> np.ndarray:
        return np.asarray(base_hand, dtype=np.float64)[self.joints]

    def config(self, c: ContactConfig) -> ContactConfig:
        return c._replace(
            hand_q=self.hand(c.hand_q),
            in_contact=np.asarray(c.in_contact)[self.pads],
            contact_normal_obj=np.asarray(c.contact_normal_obj)[self.pads],
        )


@pytest.fixture(scope="module")
def hands(tmp_path_factory):
    data = pinch_artifacts(tmp_path_factory)
    xml = object_dirs(sorted((data / "decompose").glob("shard-*")))["can_large"] / "object.xml"
    dirs = sorted((data / "contacts").glob("shard-*"))
    folder = tmp_path_factory.mktemp("thumb_order")
    base = _Hand(SECS["contacts"], xml)
    variants = {
        "thumb_first": _Hand(SECS["contacts"], xml, base.scene.hand, str(thumb_first_hand(folder))),
        "four": _Hand(SECS["contacts"], xml, base.scene.hand, str(four_finger_hand(folder))),
        "four_thumb_first": _Hand(
            SECS["contacts"], xml, base.scene.hand, str(_four_thumb_first(folder))
        ),
    }
    assert contacts_thumb(dirs) == 4
    return base, variants, grasp_configs(dirs)


def _samples(base: _Hand, configs) -> list[np.ndarray]:
    """Each configuration, and it moved off the can toward the thumb and down (a sample "for a
    thinner can") and sideways (the fitter's inputs)."""
    out = []
    for c in configs:
        hand = np.asarray(c.hand_q, dtype=np.float64)
        pads = base.proj.pads(hand)
        side = pads[-1, :2] - pads[:-1, :2].mean(axis=0)
        side /= np.linalg.norm(side)
        for shift in (np.zeros(3), np.r_[-0.02 * side, -0.01], np.r_[0.015 * side[::-1], 0.0]):
            moved = hand.copy()
            moved[:3] += shift
            out.append(moved)
    return out


def _by_name(mask, names) -> dict:
    return {n: bool(m) for n, m in zip(names, mask, strict=True)}


def _others(h: _Hand) -> tuple[str, ...]:
    return tuple(h.names[i] for i in h.fitter.others)


@pytest.mark.slow
def test_pinch_check_and_fitter_decide_alike_for_any_finger_order(hands):
    """Thumb first: the same pinch check, pinch fingers, pinch targets and mask, fitted and
    aimed placements and carry grades as dexforge_right's, sample by sample (a thumb taken to
    be the last pad, the little finger, fails every one)."""
    base, variants, configs = hands
    h = variants["thumb_first"]
    assert h.fitter.thumb == 0 and base.fitter.thumb == 4
    samples = _samples(base, configs)
    oks = 0
    for hand in samples:
        mine = h.hand(hand)
        np.testing.assert_allclose(h.proj.pads(mine), base.proj.pads(hand)[h.pads], atol=1e-12)
        a, b = base.proj.pinch(hand), h.proj.pinch(mine)
        assert (a.thumb, a.fingers, a.ok) == (b.thumb, b.fingers, b.ok)
        assert b.opposition == pytest.approx(a.opposition, abs=1e-9)
        oks += a.ok
        assert _by_name(h.fitter.pinch_fingers(mine), _others(h)) == _by_name(
            base.fitter.pinch_fingers(hand), _others(base)
        )
        ta, tb = base.fitter.targets(hand), h.fitter.targets(mine)
        assert (ta is None) == (tb is None)
        if ta is not None:
            np.testing.assert_array_equal(tb[1], ta[1][h.pads])
            np.testing.assert_allclose(tb[0], ta[0][h.pads], atol=1e-9)
    assert oks >= len(configs)  # the configurations themselves pinch
    fa = base.fitter.fit(np.stack(samples))
    fb = h.fitter.fit(np.stack([h.hand(s) for s in samples]))
    np.testing.assert_allclose(fb, fa[:, h.joints], atol=1e-6)
    want = np.array([0.6, -0.8])
    for flip in (False, True):
        aa = base.fitter.aim(np.stack(samples), want, flip)
        ab = h.fitter.aim(np.stack([h.hand(s) for s in samples]), want, flip)
        np.testing.assert_allclose(ab, aa[:, h.joints], atol=1e-9)
    top = float(base.scene.object_rest_pose[2]) * 2 - base.scene.table_top
    grades = []
    for hand in fa:
        turn = next((t for t in (0.0, -0.3, 0.3) if wrist_turn_feasible(hand, t)), 0.0)
        ahead = base.proj.pads(hand)[-1, :2] - base.proj.pads(hand)[:-1, :2].mean(axis=0)
        for d in (ahead, -ahead, want):
            grade = _carry_ready(base.fitter, hand, d, turn)
            assert _carry_ready(h.fitter, h.hand(hand), d, turn) == grade
            grades.append(grade)
        for clear in (0.0, 0.01, 0.03):
            rim = _rim_clear(base.fitter, hand, top, clear)
            assert _rim_clear(h.fitter, h.hand(hand), top, clear) == rim
    assert {1, 2} <= set(grades)  # both carry grades were compared


def _without_lf(base: _Hand, hand: np.ndarray) -> bool:
    """Whether the little finger of a dexforge_right placement is neither on the can nor among
    the pinch fitter's nearest fingers (so that a hand without it makes the same pinch)."""
    dist = np.abs(base.proj.surface.nearest(base.fitter._local(base.proj.pads(hand))).distance)
    lf = base.scene.hand.finger_index("lf")
    return dist[lf] > 0.01 and lf not in np.argsort(dist[:-1])[: base.fitter.fingers]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["four", "four_thumb_first"])
def test_a_four_finger_hand_pinches_as_the_five_finger_hand_without_its_little_finger(hands, name):
    """dexforge_right less its little finger (the thumb last, then first): where the little
    finger takes no part, the pinch check, targets and fitted placement are those of the
    five-fingered hand on its other joints; every placement runs through the functions."""
    base, variants, configs = hands
    h = variants[name]
    assert len(h.names) == 4 and h.names[h.fitter.thumb] == "th"
    samples = _samples(base, configs)
    same = [s for s in samples if _without_lf(base, s)]
    assert len(same) >= len(samples) // 2
    for hand in same:
        a, b = base.proj.pinch(hand), h.proj.pinch(h.hand(hand))
        assert (a.thumb, a.fingers, a.ok) == (b.thumb, b.fingers, b.ok)
        assert b.opposition == pytest.approx(a.opposition, abs=1e-9)
        ta, tb = base.fitter.targets(hand), h.fitter.targets(h.hand(hand))
        np.testing.assert_array_equal(tb[1], ta[1][h.pads])
        np.testing.assert_allclose(tb[0], ta[0][h.pads], atol=1e-9)
    fa = base.fitter.fit(np.stack(same))
    fb = h.fitter.fit(np.stack([h.hand(s) for s in same]))
    np.testing.assert_allclose(fb, fa[:, h.joints], atol=1e-5)
    assert all(h.fitter.pinch(f).ok for f in fb)
    every = h.fitter.fit(np.stack([h.hand(s) for s in samples]))  # the little finger's too
    assert every.shape == (len(samples), h.scene.hand.n_action) and np.isfinite(every).all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["thumb_first", "four_thumb_first"])
def test_grasp_placement_picks_the_same_pinch_for_any_finger_order(hands, name):
    """The carry's placement over the can's configurations (listed in the hand's own order)
    is dexforge_right's, mapped onto the hand's joints, for goals all around (a four-fingered
    hand: over the configurations the little finger takes no part in)."""
    base, variants, configs = hands
    h = variants[name]
    lf = base.scene.hand.finger_index("lf")
    mine = [c for c in configs if len(h.names) == 5 or not c.in_contact[lf]]
    assert mine
    rest = base.scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    theirs = [h.config(c) for c in mine]
    for angle in np.linspace(-math.pi, math.pi, 7)[:-1]:
        for dyaw in (-2.0, 0.0, 1.4):
            goal = start + np.array([0.07 * math.cos(angle), 0.07 * math.sin(angle), dyaw])
            a = grasp_placement(base.scene, mine, start, goal)
            b = grasp_placement(h.scene, theirs, start, goal)
            np.testing.assert_allclose(b, a[h.joints], atol=1e-9)
