"""The composite stage's plan on constructed upstream views: items, selector picks, and its
one-line refusals (untrained pair, missing residuals, a bad external choice file)."""

from __future__ import annotations

import json
import math

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.registry import UpstreamView
from stages.compose.config import ComposeConfig, StabilizeConfig
from stages.composite.config import CompositeConfig, SelectorStudy
from stages.composite.items import CompositeInputError, Item
from stages.composite.stage import Composite
from stages.contacts.config import ContactsConfig
from stages.primitives.config import PrimitivesConfig
from stages.release.config import ReleaseConfig
from stages.release.masks import all_masks, mask_name
from stages.release.selectors import SelectorError
from stages.release.trials import MaskStats
from tests.dvc_rules import REPO

SKILLS = ("GraspBall", "PickCan", "PourMug")


def _upstream(tmp_path, compose: ComposeConfig, stabilize: StabilizeConfig | None = None):
    gathered = tmp_path / "release" / "gathered"
    gathered.mkdir(parents=True)
    rows = []
    for skill in SKILLS:
        for m in all_masks(5):
            name = mask_name(m)
            ret = 1.0 if name.endswith("11") and name.count("1") >= 3 else 0.25
            rows.append(MaskStats(skill, name, 4, ret, 1.0, name.count("0"), 0, 1.0, math.nan))
    pq.write_table(
        pa.Table.from_pylist([r._asdict() for r in rows]), gathered / "mask_table.parquet"
    )

    def view(stage, cfg, gathered=None):
        return UpstreamView(stage, (), (), cfg, gathered)

    return {
        "decompose": view("decompose", None),
        "contacts": view("contacts", ContactsConfig()),
        "held_states": view("held_states", None),
        "held_policy": view("held_policy", None),
        "primitives": view("primitives", PrimitivesConfig()),
        "release": view("release", ReleaseConfig(), gathered),
        "stabilize": view("stabilize", stabilize or StabilizeConfig()),
        "compose": view("compose", compose),
    }


def _choices(tmp_path, doc) -> str:
    path = tmp_path / "choices.json"
    path.write_text(json.dumps(doc))
    return str(path)


def test_items_are_task_a_major_chunks_then_selector_items(tmp_path):
    compose = ComposeConfig(task_a=("GraspBall", "PickCan"), task_b=("OpenDoor", "TurnOnSwitch"))
    up = _upstream(tmp_path, compose)
    study = SelectorStudy(
        pairs=("GraspBall/OpenDoor",),
        kinds=("heuristic", "external"),
        choices_file=_choices(tmp_path, {"GraspBall/OpenDoor": "01011"}),
    )
    cfg = CompositeConfig(seeds=2, rollouts_per_seed=3, chunk_size=4, selectors=study)
    items = [Item(*i) for i in Composite().plan(cfg, up, REPO)]
    assert [(i.task_a, i.start, i.stop) for i in items] == [
        ("GraspBall", 0, 4),
        ("GraspBall", 4, 6),
        ("PickCan", 0, 4),
        ("PickCan", 4, 6),
    ]
    assert all(i.task_b == ("OpenDoor", "TurnOnSwitch") and i.mask == "" for i in items)
    assert set(items[0].methods) == set(cfg.methods)
    # the selector rows ride on their Task A's items (the same Task-A phases)
    want = (("OpenDoor", "heuristic", "00111", 1.0), ("OpenDoor", "external", "01011", 1.0))
    assert [i.extras for i in items] == [want, want, (), ()]


def test_refusals_are_one_line(tmp_path):
    compose = ComposeConfig(task_a=("GraspBall",), task_b=("OpenDoor",), kinds=("fullres",))
    up = _upstream(tmp_path, compose)
    no_sel = SelectorStudy(kinds=())
    with pytest.raises(CompositeInputError, match="were not trained by the compose stage"):
        Composite().plan(CompositeConfig(pairs=("PickCan/OpenDoor",), selectors=no_sel), up, REPO)
    with pytest.raises(CompositeInputError, match=r"row ours needs residuals \['task_b'\]"):
        Composite().plan(CompositeConfig(methods=("ours",), selectors=no_sel), up, REPO)
    # a stabilizer row needs the stabilize stage's stabilizer of every Task A compose trained
    up_b = _upstream(tmp_path / "b", compose, StabilizeConfig(task_a=("PickCan",)))
    with pytest.raises(CompositeInputError, match=r"row ours_zs needs the stabilizers of \['Gr"):
        Composite().plan(CompositeConfig(methods=("ours_zs",), selectors=no_sel), up_b, REPO)
    assert Composite().plan(CompositeConfig(methods=("fullres",), selectors=no_sel), up_b, REPO)
    bad = SelectorStudy(
        pairs=("GraspBall/OpenDoor",),
        kinds=("external",),
        choices_file=_choices(tmp_path, {"GraspBall/OpenDoor": "11110"}),
    )
    with pytest.raises(SelectorError, match="releases 1 finger") as err:
        Composite().plan(CompositeConfig(methods=("decomp",), selectors=bad), up, REPO)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("profile", ["default", "study", "full"])
def test_profiles_evaluate_the_finger_row_exactly_where_they_train_it(profile):
    """A profile that trains the -Finger row's residuals (mask 11111) also evaluates the row,
    and one that evaluates it trains them: neither an unused hour of training nor a refusal."""
    from pipeline.config import load_params

    params = load_params(REPO / "params.yaml", profile=profile)
    trains = "task_b_nofinger" in params["compose"]["kinds"]
    assert trains == ("stabilizer_nofinger" in params["stabilize"]["kinds"])
    methods = params["composite"].get("methods", CompositeConfig().methods)
    assert trains == ("no_finger" in methods)
    assert (profile != "default") == trains  # the default's budget leaves the row out
    # and the composite stage accepts the profile's rows against its trained kinds
    from pipeline.registry import load_stage_package
    from pipeline.upstream import load_configs
    from stages.composite.items import check_residuals

    load_stage_package()
    cfgs = load_configs(params, ["compose", "stabilize", "composite"])
    check_residuals(cfgs["composite"].methods, cfgs["compose"], cfgs["stabilize"])


def test_the_finger_row_needs_the_nofinger_kinds():
    """-Finger runs the mask-11111 stabilizer and wrist-only Task-B residual, the kinds the
    stabilize and compose stages train as *_nofinger; without them it is refused."""
    from stages.composite.items import check_residuals

    plain = ComposeConfig(kinds=("task_b", "fullres")), StabilizeConfig(kinds=("stabilizer",))
    with pytest.raises(CompositeInputError, match=r"\['stabilizer_nofinger', 'task_b_nofinger'\]"):
        check_residuals(("no_finger",), *plain)
    check_residuals(
        ("ours", "no_finger"),
        ComposeConfig(kinds=("task_b", "task_b_nofinger")),
        StabilizeConfig(kinds=("stabilizer", "stabilizer_nofinger")),
    )
    # a stabilizer row of the -Finger kind needs it for every Task A compose trained too
    with pytest.raises(CompositeInputError, match="needs the stabilizers of"):
        check_residuals(
            ("no_finger",),
            ComposeConfig(task_a=("GraspBall",), kinds=("task_b_nofinger",)),
            StabilizeConfig(task_a=("PickCan",), kinds=("stabilizer_nofinger",)),
        )


def test_the_table_states_each_residual_kinds_ppo_budget():
    from stages.composite.stage import budget_line

    base = ComposeConfig(kinds=("task_b", "fullres"))
    compose = ComposeConfig(kinds=("task_b", "fullres"), budget_scale={"OpenMicrowave": 3})
    stab = StabilizeConfig()
    line = budget_line(compose, stab)
    tb, fr = base.task_b_ppo.total_steps, base.fullres.total_steps
    assert f"stabilizers {stab.ppo.total_steps:,} each" in line
    assert f"Task-B residuals {tb:,} (OpenMicrowave: {3 * tb:,})" in line
    assert f"FullRes. {fr:,} (OpenMicrowave: {3 * fr:,})" in line
    assert "-Finger" not in line
    plain = budget_line(base, stab)
    assert "OpenMicrowave" not in plain and f"Task-B residuals {tb:,};" in plain
