"""dvc.yaml checked against the stage registry, the stages' imports and params.yaml (the rules:
tests/dvc_rules.py), and each rule shown to catch the mistake it is for."""

from __future__ import annotations

import ast
import copy
from typing import Any

import pytest
import yaml

from pipeline.imports import asset_literals
from tests.dvc_rules import REPO, SHARD_ITEM, Expected, dvc_problems


@pytest.fixture(scope="module")
def expected() -> Expected:
    return Expected()


@pytest.fixture(scope="module")
def dvc() -> dict[str, Any]:
    return yaml.safe_load((REPO / "dvc.yaml").read_text())


def test_dvc_yaml_matches_registry_code_and_params(dvc, expected):
    problems = dvc_problems(dvc, expected)
    assert not problems, "\n".join(problems)


def _edit(doc: dict[str, Any], stage: str, key: str, fn) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    spec = doc["stages"][stage]
    spec[key] = fn(spec.get(key))
    return doc


def _drop(value: str):
    return lambda items: [i for i in items if (i if isinstance(i, str) else next(iter(i))) != value]


def _sharded_synthesize(doc: dict[str, Any], shards: list[str]) -> dict[str, Any]:
    """synthesize as a shard matrix and a --gather stage (the form dvc.yaml had before)."""
    doc = copy.deepcopy(doc)
    spec = doc["stages"]["synthesize"]
    spec["matrix"] = {"shard": shards}
    spec["cmd"] = f"python -m pipeline.stage synthesize --shard {SHARD_ITEM} --strict"
    spec["outs"] = [{f"data/synthesize/shard-{SHARD_ITEM}": {"persist": True}}]
    metrics = spec.pop("metrics")
    doc["stages"]["synthesize_metrics"] = {
        "cmd": "python -m pipeline.stage synthesize --gather",
        "deps": [d for d in spec["deps"]] + [f"data/synthesize/shard-{k}" for k in shards],
        "params": spec["params"],
        "metrics": metrics,
    }
    return doc


MUTATIONS = {
    "missing code dep": (
        lambda d: _edit(d, "contacts", "deps", _drop("stages/sim")),
        "dvc.yaml stage 'contacts': deps miss 'stages/sim' (in the import closure",
    ),
    "extra code dep": (
        lambda d: _edit(d, "decompose", "deps", lambda v: [*v, "stages/policies"]),
        "dvc.yaml stage 'decompose': deps list 'stages/policies', which the stage neither",
    ),
    "missing input data": (
        lambda d: _edit(d, "release", "deps", _drop("data/held_states")),
        "stage 'release': deps miss 'data/held_states' ('held_states' is in release.inputs)",
    ),
    "missing asset": (
        lambda d: _edit(d, "held_states", "deps", _drop("assets/hands")),
        "stage 'held_states': deps miss 'assets/hands' (its code names it)",
    ),
    "asset of an upstream stage": (
        lambda d: _edit(d, "contacts", "deps", lambda v: [*v, "assets/objects"]),
        "stage 'contacts': deps list 'assets/objects'",
    ),
    "params section not hashed": (
        lambda d: _edit(d, "contacts", "params", lambda v: [*v, "train"]),
        "stage 'contacts': params list section 'train', which contacts's params hash does not",
    ),
    "params section missing": (
        lambda d: _edit(d, "evaluate", "params", _drop("contacts")),
        "stage 'evaluate': params miss section 'contacts' (it enters evaluate's params hash",
    ),
    "outs not persisted": (
        lambda d: _edit(d, "train", "outs", lambda v: ["data/train"]),
        "stage 'train': outs {'data/train': {}}; must be exactly {'data/train': {'persist': True}}",
    ),
    "metrics cached": (
        lambda d: _edit(d, "evaluate", "metrics", lambda v: ["metrics/evaluate.json"]),
        "stage 'evaluate': metrics {'metrics/evaluate.json': {}}; must be exactly",
    ),
    "not strict": (
        lambda d: _edit(d, "synthesize", "cmd", lambda v: v.replace(" --strict", "")),
        "stage 'synthesize': cmd lacks --strict",
    ),
    "hidden override": (
        lambda d: _edit(d, "contacts", "cmd", lambda v: f"{v} --set contacts.seed=1"),
        "stage 'contacts': cmd sets --set, which runs something other than",
    ),
    "unknown flag": (
        lambda d: _edit(d, "contacts", "cmd", lambda v: f"{v} --fast"),
        "stage 'contacts': cmd `python -m pipeline.stage contacts --strict --fast` does not parse",
    ),
    "unregistered stage": (
        lambda d: _edit(d, "release", "cmd", lambda v: v.replace("release", "relase")),
        "stage 'release': cmd runs 'relase', not a registered stage; valid: decompose",
    ),
    "registered stage without a DVC stage": (
        lambda d: {**d, "stages": {k: v for k, v in d["stages"].items() if k != "held_states"}},
        "dvc.yaml: registered stage 'held_states' is run by no DVC stage",
    ),
    "matrix off num_shards": (
        lambda d: _sharded_synthesize(d, ["00000", "00001", "00002"]),
        "stage 'synthesize': matrix shard entries ['00000', '00001', '00002'] != "
        "['00000', '00001', '00002', '00003'] (synthesize.num_shards = 4 in params.yaml)",
    ),
    "plot of another shard's model": (
        lambda d: {
            **d,
            "plots": [{"data/train/shard-00003/plots/tafonet_loss.csv": {"x": "step"}}],
        },
        "plots: 'data/train/shard-00003/plots/tafonet_loss.csv': shard 3 trains ['dexmove']",
    ),
}


@pytest.mark.parametrize("mutation", sorted(MUTATIONS))
def test_each_kind_of_disagreement_is_named(dvc, expected, mutation):
    edit, message = MUTATIONS[mutation]
    problems = dvc_problems(edit(dvc), expected)
    assert any(message in p for p in problems), "\n".join(problems)
    assert len(problems) <= 3, "\n".join(problems)  # the one mistake, not a cascade


def test_a_shard_matrix_with_a_gather_stage_is_accepted(dvc, expected):
    shards = [f"{k:05d}" for k in range(expected.num_shards("synthesize"))]
    assert dvc_problems(_sharded_synthesize(dvc, shards), expected) == []
    gathered = _sharded_synthesize(dvc, shards)
    gathered["stages"]["synthesize_metrics"]["outs"] = ["data/synthesize/gathered"]
    assert dvc_problems(gathered, expected) == [
        "dvc.yaml stage 'synthesize_metrics': outs ['data/synthesize/gathered']; must be "
        "exactly []"  # synthesize has no stage-level outputs (release has)
    ]
    no_gather = _sharded_synthesize(dvc, shards)
    del no_gather["stages"]["synthesize_metrics"]
    assert dvc_problems(no_gather, expected) == [
        "dvc.yaml: registered stage 'synthesize' is run by ['shards']; valid: one DVC stage, "
        "or a shard matrix and one --gather stage"
    ]


def testasset_literals_are_path_constants_and_path_joins():
    tree = ast.parse(
        'A = Path("assets/objects/catalog.yaml")\n'
        'B = Path(__file__).parents[2] / "assets" / "hands" / "x"\n'
        'C = "the catalog in assets/objects/ (help text)"\n'
        'D = root / "assets"\n'
    )
    found = set().union(*(asset_literals(n) for n in ast.walk(tree)))
    assert found == {"assets/objects", "assets/hands"}


def test_only_a_source_stage_may_list_a_root_outside_the_repository(dvc, expected):
    ycb = _edit(dvc, "decompose", "deps", lambda v: [*v, "/data/ycb"])  # README: source ycb
    assert dvc_problems(ycb, expected) == []
    elsewhere = _edit(dvc, "contacts", "deps", lambda v: [*v, "/data/ycb"])
    assert [p for p in dvc_problems(elsewhere, expected) if "'/data/ycb'" in p] == [
        "dvc.yaml stage 'contacts': deps list '/data/ycb', which the stage neither imports, "
        "reads nor takes as input (an edit there would rerun it for nothing); remove it, or "
        "add it to UNSEEN_DEPS with why"
    ]


def test_code_versions_cover_every_package_dvc_watches(expected):
    """A stage package that DVC reruns a stage for but its code version (Stage.code_dirs)
    missed would let a stale shard verify as current when the stage is run without DVC."""
    for name, cls in expected.stages.items():
        versioned = {str(p.relative_to(REPO)) for p in cls.code_dirs(REPO)}
        assert expected.code[name] - {"pipeline"} <= versioned, name
