"""The contact policy's training clouds (stages/train/clouds.py)."""

import dataclasses

import numpy as np
import pytest

from stages.decompose.reader import object_dirs
from stages.sim.surface import ObjectSurface, object_points
from stages.train.clouds import CloudError, CloudSource

pytestmark = pytest.mark.slow

REST = np.array([0.5, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0])


def _objects(upstream):
    return object_dirs(sorted((upstream / "decompose").glob("shard-*")))


def test_observed_clouds_are_fresh_per_draw_and_a_function_of_the_seed(upstream):
    objects = _objects(upstream)
    a = CloudSource(objects, 64, 0.1, "observed", 0.002, seed=0)
    b = CloudSource(objects, 64, 0.1, "observed", 0.002, seed=0)
    first, second = a("box", REST), a("box", REST)
    assert first.shape == (64, 3) and not np.array_equal(first, second)  # a new cloud each
    np.testing.assert_array_equal(b("box", REST), first)  # the k-th draw is the seed's
    np.testing.assert_array_equal(b("box", REST), second)
    other = CloudSource(objects, 64, 0.1, "observed", 0.002, seed=1)("box", REST)
    assert not np.array_equal(other, first)
    # on the visual surface, not the hulls' vertices, with the noise asked for
    exact = CloudSource(objects, 64, 0.1, "observed", 0.0)("box", REST)
    verts = ObjectSurface(objects["box"] / "object.xml").vertices + REST[:3] - [0, 0, 0.1]
    nearest = np.min(np.linalg.norm(exact[:, None] - verts[None], axis=-1), axis=1)
    assert np.median(nearest) > 1e-3
    assert np.all(exact >= verts.min(0) - 0.003) and np.all(exact <= verts.max(0) + 0.003)
    noisy = CloudSource(objects, 64, 0.1, "observed", 0.004)("box", REST)
    assert np.std(noisy - exact) == pytest.approx(0.004, rel=0.25)  # same draw, plus noise


def test_hull_clouds_are_the_fixed_hull_vertex_cloud(upstream):
    objects = _objects(upstream)
    src = CloudSource(objects, 32, 0.1)
    want = object_points(objects["box"] / "object.xml", 32, REST, 0.1)
    np.testing.assert_array_equal(src("box", REST), want)
    np.testing.assert_array_equal(src("box", REST), want)
    assert src.drawn == 0


def test_bad_kind_noise_and_object_are_one_line_errors(upstream):
    objects = _objects(upstream)
    with pytest.raises(CloudError, match="unknown cloud kind 'depth'; valid"):
        CloudSource(objects, 32, 0.1, "depth")
    with pytest.raises(CloudError, match="noise must be >= 0"):
        CloudSource(objects, 32, 0.1, "observed", -0.001)
    with pytest.raises(CloudError, match="'teapot' is not in the decompose artifact"):
        CloudSource(objects, 32, 0.1, "observed")("teapot", REST)


def test_contact_training_arrays_use_the_cloud_kind_asked_for(upstream):
    """hull: every sample of an object and pose shares one cloud; observed: each has its own,
    the goals and hands unchanged (only the input cloud differs)."""
    from stages.train.stage import model_arrays
    from tests.stages.train.test_stage import _views

    cfg, views = _views(upstream)
    hull = dataclasses.replace(cfg, contact=dataclasses.replace(cfg.contact, cloud="hull"))
    seen = dataclasses.replace(cfg, contact=dataclasses.replace(cfg.contact, cloud="observed"))
    a, b = model_arrays("contact", hull, views), model_arrays("contact", seen, views)
    for key in ("goal", "hand"):
        np.testing.assert_array_equal(a[key], b[key])
    distinct = lambda pts: len({p.tobytes() for p in pts})  # noqa: E731
    assert distinct(b["points"]) == len(b["points"]) > distinct(a["points"])
    np.testing.assert_array_equal(model_arrays("contact", seen, views)["points"], b["points"])
