"""The fast collision queries of the contacts stage agree with the reference serial queries.

Reference: :meth:`Acceptor.set` (``mj_resetData`` + ``mj_fwdPosition``) for contacts and a loop
over every hull for nearest points. The fast queries must return *exactly* the same numbers
(``np.array_equal``, tolerance 0): the stage's output is meant to be bit for bit unchanged.
"""

import mujoco
import numpy as np
import pytest

from stages.contacts.acceptance import Acceptor
from stages.contacts.config import ContactsConfig
from stages.contacts.filters import FingerCloser
from stages.contacts.grasp import closed_pose, min_horizontal_width
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface, SurfacePoint


def _random_configs(scene, rng, n):
    """Hand configurations around the object: wrist within 5 cm / 0.6 rad of the mount
    (many touch or penetrate the object or the table), fingers open to past neutral."""
    spec, m = scene.hand, scene.model
    open_q, neutral = spec.pose_vector("open"), spec.pose_vector("neutral")
    lim = m.jnt_range[[m.joint(j).id for j in spec.finger_joints]]
    for _ in range(n):
        wrist = rng.uniform(-1, 1, 6) * np.array([0.05, 0.05, 0.05, 0.6, 0.6, 0.6])
        alpha = rng.uniform(0.0, 2.2, len(open_q))
        yield wrist, np.clip(open_q + alpha * (neutral - open_q), lim[:, 0], lim[:, 1])


def _contacts(d, keep=None):
    n = d.ncon
    rows = [
        (int(g[0]), int(g[1]), float(x), *map(float, p))
        for g, x, p in zip(d.contact.geom[:n], d.contact.dist[:n], d.contact.pos[:n], strict=True)
    ]
    return sorted(r for r in rows if keep is None or keep(r[0], r[1]))


@pytest.fixture(scope="module")
def mug(mug_xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, mug_xml)
    surface = ObjectSurface(mug_xml)
    return cfg, scene, surface, Acceptor(cfg, scene, surface)


def test_collide_and_the_per_finger_filters_find_the_reference_contacts(mug):
    _, scene, _, acc = mug
    m = scene.model
    masks = [a.copy() for a in (m.geom_contype, m.geom_conaffinity, m.body_contype)]
    rng = np.random.default_rng(0)
    seen = 0
    for wrist, q in _random_configs(scene, rng, 60):
        ref = acc.set(wrist, q)
        full = _contacts(ref)
        assert _contacts(acc.collide(wrist, q)) == full  # same contacts, same order below
        d = acc.collide(wrist, q)
        assert np.array_equal(d.contact.dist[: d.ncon], ref.contact.dist[: ref.ncon])
        for f in range(len(scene.hand.fingers)):
            mine = acc._geom_finger == f

            def keep(g1, g2, mine=mine):
                return bool(mine[g1] or mine[g2]) and not bool(mine[g1] and mine[g2])

            want = [c for c in full if keep(c[0], c[1])]
            got = _contacts(acc.collide_finger(f, wrist, q))
            assert got == want
            seen += len(want)
    assert seen > 200  # the random poses do touch
    for before, now in zip(
        masks, (m.geom_contype, m.geom_conaffinity, m.body_contype), strict=True
    ):
        assert np.array_equal(before, now)  # the filtered copies leave the scene's model alone


def _nearest_all_hulls(surface, points, distmax=1.0):
    """The reference: every hull queried, the first strictly nearest kept."""
    m, d, ft = surface.model, surface.data, np.zeros(6)
    out = []
    for x in points:
        d.geom_xpos[surface.probe] = x
        best, to = np.inf, None
        for g in surface.hulls:
            dist = mujoco.mj_geomDistance(m, d, int(g), surface.probe, distmax, ft)
            if dist < best:
                best, to = dist, ft[:3].copy()
        out.append((best, to))
    return out


def test_pruned_nearest_equals_the_all_hull_query(mug):
    _, _, surface, _ = mug
    assert len(surface.hulls) > 10
    rng = np.random.default_rng(1)
    lo, hi = surface.bbox
    points = rng.uniform(lo - 0.03, hi + 0.03, size=(300, 3))
    got = surface.nearest(points)
    ref = _nearest_all_hulls(surface, points)
    inside = 0
    for i, (dist, to) in enumerate(ref):
        assert to is not None
        assert np.array_equal(got.point[i], to)
        assert got.distance[i] == dist + 1e-5  # the probe sphere's radius
        inside += dist < 0
    assert 0 < inside < len(points)  # inside and outside queries
    assert isinstance(got, SurfacePoint)


def test_pruned_pad_distance_equals_the_all_hull_query(mug):
    _, scene, _, acc = mug
    _, _, hulls, pads, _ = acc._geoms
    rng = np.random.default_rng(2)
    m, ft, checked = acc.model, np.zeros(6), 0
    for wrist, q in _random_configs(scene, rng, 40):
        acc.set(wrist, q)
        for f in range(len(pads)):
            best, point = 0.05, None
            for h in hulls:
                dist = mujoco.mj_geomDistance(m, acc.data, int(pads[f]), int(h), 0.05, ft)
                if dist < best:
                    best, point = dist, ft[3:].copy()
            dist, p = acc.pad_distance(f)
            assert dist == best
            assert (p is None and point is None) or np.array_equal(p, point)
            checked += point is not None
    assert checked > 20


def test_min_horizontal_width_bounds_every_horizontal_width(mug, can_xml):
    for surface in (mug[2], ObjectSurface(can_xml)):
        low = min_horizontal_width(surface)
        psi = np.linspace(0.0, np.pi, 3601)
        a = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=1)
        widths = np.array([surface.support(v) + surface.support(-v) for v in a])
        assert widths.min() >= low - 1e-12  # a lower bound of every width ...
        assert widths.min() - low < 1e-4  # ... and the minimum (dense sampling is above it)


def test_finger_closer_touches_exactly_where_the_acceptor_does(mug):
    cfg, scene, surface, acc = mug
    ref = Acceptor(cfg, scene, surface, reference=True)
    closer = FingerCloser(acc)
    m, spec = scene.model, scene.hand
    closed = closed_pose(spec, m.jnt_range[[m.joint(j).id for j in spec.finger_joints]])
    rng = np.random.default_rng(3)
    outcomes = set()
    for wrist, q in _random_configs(scene, rng, 30):
        for f in range(len(spec.fingers)):
            got = closer.first_touch(wrist, q, f, closed)
            assert got == acc.first_touch(wrist, q, f, closed)
            assert got == ref.first_touch(wrist, q, f, closed)
            assert type(got[0]) is float and type(got[1]) is bool
            outcomes.add((got[0] == 1.0, got[0] == 0.0, got[1]))
        steps = int(rng.integers(2, 9))  # another grid
        assert closer.first_touch(wrist, q, 0, closed, steps) == ref.first_touch(
            wrist, q, 0, closed, steps
        )
    assert len(outcomes) >= 3  # never touching, touching on the tip and blocked all occur
    with pytest.raises(ValueError, match="per-finger models"):
        FingerCloser(ref)


def test_blocked_is_the_per_contact_rule(mug):
    """The vectorised ``blocked`` against the per-contact loop it replaced."""
    _, scene, _, acc = mug
    hand, obj, _, _, _ = acc._geoms

    def loop(d, object_depth):
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            if hand[g1] == hand[g2]:
                continue
            other = g2 if hand[g1] else g1
            if (obj[other] and c.dist < -object_depth) or (not obj[other] and c.dist < 0.0):
                return True
        return False

    rng = np.random.default_rng(4)
    seen = set()
    for wrist, q in _random_configs(scene, rng, 80):
        for depth in (0.0, 0.005):
            want = loop(acc.set(wrist, q), depth)
            assert acc.blocked(wrist, q, depth) is want
            seen.add(want)
    assert seen == {True, False}
