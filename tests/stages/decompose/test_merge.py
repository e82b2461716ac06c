"""Greedy least-added-volume hull merge (stages/decompose/merge.py)."""

import itertools

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from stages.decompose.merge import merge_by_volume


def _box(lo, hi) -> np.ndarray:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array(list(itertools.product((0, 1), repeat=3)), float)
    return lo + corners * (hi - lo)  # (8, 3)


def _volume(points: np.ndarray) -> float:
    return float(ConvexHull(points).volume)


def test_adjacent_pair_is_merged_before_a_distant_one():
    a = _box([0, 0, 0], [1, 1, 1])
    b = _box([1, 0, 0], [2, 1, 1])  # shares a face with a: merging adds nothing
    c = _box([5, 0, 0], [6, 1, 1])
    res = merge_by_volume([a, b, c], cap=2)
    assert res.merges == 1
    assert res.added_volume == pytest.approx(0.0, abs=1e-9)
    assert sorted(_volume(h) for h in res.hulls) == pytest.approx([1.0, 2.0])
    # order follows the oldest member: the merged a+b first, then c
    assert _volume(res.hulls[0]) == pytest.approx(2.0)


def test_thin_l_shape_merges_the_cheapest_pair():
    # three thin slabs: a-b collinear (cheap), b-c at a right angle (fills a corner square)
    a = _box([0, 0, 0], [1, 0.1, 0.1])
    b = _box([1, 0, 0], [2, 0.1, 0.1])
    c = _box([1.9, 0.1, 0], [2.0, 1.1, 0.1])
    res = merge_by_volume([a, b, c], cap=2)
    vols = sorted(_volume(h) for h in res.hulls)
    assert vols == pytest.approx([0.01, 0.02])
    assert res.added_volume == pytest.approx(0.0, abs=1e-9)


def test_overlap_is_counted_once_in_the_added_volume():
    a = _box([0, 0, 0], [2, 1, 1])
    b = _box([1, 0, 0], [3, 1, 1])  # overlaps a by 1; the joint hull adds nothing to the union
    res = merge_by_volume([a, b], cap=1)
    assert _volume(res.hulls[0]) == pytest.approx(3.0)
    assert res.added_volume == pytest.approx(0.0, abs=1e-9)


def test_every_input_point_stays_covered_and_result_is_deterministic():
    rng = np.random.default_rng(3)
    hulls = [c + rng.normal(scale=0.3, size=(12, 3)) for c in rng.uniform(0, 4, size=(15, 3))]
    first = merge_by_volume(hulls, cap=4)
    second = merge_by_volume(hulls, cap=4)
    assert len(first.hulls) == 4 and first.merges == 11
    for x, y in zip(first.hulls, second.hulls, strict=True):
        np.testing.assert_array_equal(x, y)
    inside = np.zeros(sum(len(h) for h in hulls), bool)
    points = np.concatenate(hulls)
    for h in first.hulls:
        inside |= Delaunay(h).find_simplex(points, tol=1e-9) >= 0
    assert inside.all()


def test_disconnected_hulls_still_reach_the_cap():
    hulls = [_box([10 * i, 0, 0], [10 * i + 1, 1, 1]) for i in range(4)]
    res = merge_by_volume(hulls, cap=1)
    assert len(res.hulls) == 1 and res.merges == 3


def test_at_or_under_cap_is_unchanged_and_bad_arguments_raise():
    a, b = _box([0, 0, 0], [1, 1, 1]), _box([3, 0, 0], [4, 1, 1])
    res = merge_by_volume([a, b], cap=2)
    assert res.merges == 0 and len(res.hulls) == 2
    with pytest.raises(ValueError, match="cap=0"):
        merge_by_volume([a, b], cap=0)
    with pytest.raises(ValueError, match="max_vertices=-1"):
        merge_by_volume([a, b], cap=1, max_vertices=-1)


def test_vertex_limit_defers_merges_that_grow_too_many_vertices():
    # a-b is the cheapest merge (adds ~0.04) but its hull has 12 vertices; a-c adds the 0.06
    # gap and stays a box (8 vertices)
    a = _box([0, 0, 0], [1, 1, 1])
    b = _box([1, 0.02, 0.02], [2, 0.98, 0.98])
    c = _box([0, 1.06, 0], [1, 2.06, 1])
    unlimited = merge_by_volume([a, b, c], cap=2)
    limited = merge_by_volume([a, b, c], cap=2, max_vertices=8)
    assert max(len(h) for h in unlimited.hulls) > 8
    assert max(len(h) for h in limited.hulls) <= 8
    assert unlimited.added_volume == pytest.approx(0.0392, abs=1e-3)  # frustum minus b
    assert limited.added_volume == pytest.approx(0.06, abs=1e-9)


def _row(n: int) -> list[np.ndarray]:
    return [_box([k, 0, 0], [k + 1, 1, 1]) for k in range(n)]


def test_a_guard_that_blocks_nothing_changes_nothing():
    hulls = _row(5) + [_box([0, 1, 0], [2, 1.2, 1])]
    plain = merge_by_volume(hulls, cap=2)
    guarded = merge_by_volume(hulls, cap=2, guard=lambda m, pair, others: False, limit=6)
    assert guarded.merges == plain.merges
    for a, b in zip(plain.hulls, guarded.hulls, strict=True):
        np.testing.assert_array_equal(a, b)


def test_blocked_merges_stop_at_the_limit_not_the_cap():
    hulls = _row(6)
    block = lambda merged, pair, others: True  # noqa: E731
    assert len(merge_by_volume(hulls, cap=2, guard=block, limit=6).hulls) == 6
    res = merge_by_volume(hulls, cap=2, guard=block, limit=4)
    assert len(res.hulls) == 4 and res.merges == 2  # forced down to the limit only


def test_the_guard_sees_the_merged_hull_and_keeps_the_blocked_piece_apart():
    """A guard blocking every merge whose hull reaches x > 4: the last box stays on its own."""
    seen = []

    def guard(merged, pair, others):
        seen.append((merged.points[merged.vertices][:, 0].max(), len(pair), len(others)))
        return merged.points[merged.vertices][:, 0].max() > 4.5

    res = merge_by_volume(_row(5), cap=1, guard=guard, limit=2)
    assert len(res.hulls) == 2
    assert sorted(h[:, 0].max() for h in res.hulls) == [4.0, 5.0]
    assert all(n == 2 for _, n, _ in seen)


def test_blocked_merges_are_taken_least_bad_first():
    """Every merge blocked (a guard's value in (0, 1) blocks), worse the farther left its hull
    starts: forced from 6 boxes down to 4 with least_far, the two merges taken are the
    rightmost (boxes 3-5), not the leftmost that index order takes among these equal added
    volumes (0: the boxes touch) without it."""

    def guard(merged, pair, others):
        return 0.9 - float(merged.points[merged.vertices][:, 0].min()) / 10

    by_volume = merge_by_volume(_row(6), cap=2, guard=guard, limit=4)
    spans = sorted((h[:, 0].min(), h[:, 0].max()) for h in by_volume.hulls)
    assert spans == [(0.0, 2.0), (2.0, 4.0), (4.0, 5.0), (5.0, 6.0)]  # index order
    res = merge_by_volume(_row(6), cap=2, guard=guard, limit=4, least_far=True)
    assert len(res.hulls) == 4 and res.merges == 2
    spans = sorted((h[:, 0].min(), h[:, 0].max()) for h in res.hulls)
    assert spans == [(0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 6.0)]
