"""Fixtures: a real held_states shard (ball and mug seed grasps) and a release run on it."""

from pathlib import Path

import pytest

import stages.decompose.stage  # noqa: F401  (registers the stage)
from pipeline.registry import ItemContext, ShardContext, UpstreamView
from pipeline.runner import RunSpec, run_stage
from stages.contacts.config import ContactsConfig
from stages.decompose.reader import object_dirs
from stages.held_states.config import HeldStatesConfig
from stages.held_states.stage import HeldStates, plan_items
from stages.release.config import ReleaseConfig
from stages.release.stage import Release
from tests.settings import fast
from tests.stages.held_states.grasp_helpers import make_grasps

REPO = Path(__file__).resolve().parents[3]


def run_items(stage, cfg, items, upstream, out: Path, num_shards: int = 1):
    out.mkdir(parents=True)
    results = [
        stage.process(item, ItemContext(stage.name, cfg, k, k, out, upstream, repo_root=REPO))
        for k, item in enumerate(items)
    ]
    ctx = ShardContext(stage.name, cfg, 0, num_shards, (0, len(items)), out, upstream, REPO)
    return results, stage.write_shard(results, ctx)


@pytest.fixture(scope="session")
def held_upstream(tmp_path_factory):
    root = tmp_path_factory.mktemp("release_data")
    (rep,) = run_stage(
        RunSpec("decompose", fast({"decompose": {"objects": ["ball", "mug"]}}), root, REPO)
    )
    objects = object_dirs([rep.path])
    contacts_cfg = ContactsConfig()
    grasps = make_grasps(contacts_cfg.scene, objects, count=4, seed=1)
    cfg = HeldStatesConfig(skills=("GraspBall", "PourMug"), max_attempts=4, chunk_size=4)
    upstream = {
        "decompose": UpstreamView("decompose", (rep.path,), ({},), None),
        "contacts": UpstreamView("contacts", (root / "contacts",), ({},), contacts_cfg),
    }
    items = plan_items(cfg, objects, grasps, contacts_cfg.scene)
    held = root / "held_states" / "shard-00000"
    run_items(HeldStates(), cfg, items, upstream, held)
    return {**upstream, "held_states": UpstreamView("held_states", (held,), ({},), cfg)}, root


@pytest.fixture(scope="session")
def release_run(held_upstream):
    upstream, root = held_upstream
    cfg = ReleaseConfig(skills=("GraspBall", "PourMug"), trials_per_mask=2, held_source="ik")
    stage = Release()
    items = stage.plan(cfg, upstream, REPO)
    results, shard = run_items(stage, cfg, items, upstream, root / "release" / "shard-00000")
    gathered = root / "release" / "gathered"
    gathered.mkdir()
    stage.gather([root / "release" / "shard-00000"], cfg, upstream, gathered)
    return cfg, items, results, shard, root / "release" / "shard-00000", gathered
