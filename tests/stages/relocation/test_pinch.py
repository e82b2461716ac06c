"""Pinch fitting of contact-policy placements (stages/relocation/pinch.py) on the real can."""

import numpy as np
import pytest

from pipeline.config import build_config
from stages.contacts.config import ContactsConfig
from stages.decompose.reader import object_dirs
from stages.relocation.pinch import PinchFitter
from stages.relocation.placement import PadProjector
from stages.sim.scene_config import scene_from_config
from stages.train.reader import grasp_configs
from tests.stages.relocation.pinch import SECS, pinch_artifacts

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def can(tmp_path_factory):
    data = pinch_artifacts(tmp_path_factory)
    xml = object_dirs(sorted((data / "decompose").glob("shard-*")))["can_large"] / "object.xml"
    scene = scene_from_config(build_config(ContactsConfig, SECS["contacts"], "contacts"), xml)
    configs = grasp_configs(sorted((data / "contacts").glob("shard-*")))
    return PadProjector(scene, xml), np.asarray(configs[0].hand_q, dtype=np.float64)


def test_pinch_check_sees_an_opposed_grasp_and_a_hand_moved_off_it(can):
    proj, hand = can
    pinch = proj.pinch(hand)
    assert pinch.ok and pinch.thumb and pinch.fingers >= 1 and pinch.opposition < -0.5
    away = hand.copy()
    away[2] += 0.03  # 3 cm up: the pads leave the can's wall
    assert not proj.pinch(away).ok


def test_fitter_refits_a_sample_made_for_a_smaller_object_into_a_pinch(can):
    proj, hand = can
    fitter = PinchFitter(proj)
    # a sample "for a thinner can": the wrist 2 cm off toward the thumb side and 1 cm low, so
    # the thumb sinks in and the fingers hover short of the far wall
    pads = proj.pads(hand)
    side = pads[-1, :2] - pads[:-1, :2].mean(axis=0)
    wrong = hand.copy()
    wrong[:2] -= 0.02 * side / np.linalg.norm(side)
    wrong[2] -= 0.01
    assert not proj.pinch(wrong).ok
    target, mask = fitter.targets(wrong)
    assert mask[-1] and mask[:-1].sum() == fitter.fingers
    fitted = fitter.fit(wrong[None])[0]
    assert fitter.pinch(fitted).ok
    err = np.linalg.norm(proj.pads(fitted)[mask] - target[mask], axis=1)
    assert err.max() < 2e-3
    # targets lie on the can's wall, a standoff outside it, within its height band
    local = fitter._local(target[mask])
    dist = proj.surface.nearest(local).distance
    np.testing.assert_allclose(dist, fitter.standoff, atol=1.5e-3)
    lo, hi = fitter.band
    assert ((local[:, 2] >= lo - 1e-9) & (local[:, 2] <= hi + 1e-9)).all()


def test_fitter_rejects_bad_settings(can):
    proj, _ = can
    with pytest.raises(ValueError, match="fingers"):
        PinchFitter(proj, fingers=0)
    with pytest.raises(ValueError, match="standoff"):
        PinchFitter(proj, standoff=-0.001)


def test_rim_clearance_measures_the_pinching_pads_below_the_objects_top(can):
    from stages.evaluate.policies import _rim_clear

    proj, hand = can
    fitter = PinchFitter(proj)
    pads = proj.pads(hand)
    on = np.append(fitter.pinch_fingers(hand), True)
    assert on[-1] and on[:-1].any()
    top = float(proj.scene.object_rest_pose[2]) * 2 - proj.scene.table_top  # an upright can
    margin = top - float(pads[on, 2].max())
    assert 0.0 < margin < 0.05  # the expert pinches the can's wall below its rim
    assert _rim_clear(fitter, hand, top, margin - 1e-4)
    assert not _rim_clear(fitter, hand, top, margin + 1e-4)
    up = hand.copy()
    up[2] += 0.002  # 2 mm higher: 2 mm less clearance, still on the wall
    assert fitter.pinch(up).ok
    assert not _rim_clear(fitter, up, top, margin - 1e-3)
