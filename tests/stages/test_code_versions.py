"""Every stage's code version covers the packages of the stages it reads (their readers)."""

from __future__ import annotations

from pathlib import Path

from pipeline import registry

REPO = Path(__file__).resolve().parents[2]


def _dexforge_stages() -> dict:
    """The stages package's stages (other tests may register toy stages in this process)."""
    registry.load_stage_package()
    return {n: c for n, c in registry.all_stages().items() if c.__module__.startswith("stages.")}


def test_code_dirs_cover_own_and_input_stage_packages():
    stages = _dexforge_stages()
    assert {"decompose", "contacts", "evaluate"} <= set(stages)
    for name, cls in stages.items():
        dirs = cls.code_dirs(REPO)
        assert dirs[0] == REPO / "stages" / name, name
        for up in cls.inputs:
            assert REPO / "stages" / up in dirs, (name, up)
        assert len(dirs) == len(set(dirs)), name
    evaluate = stages["evaluate"].code_dirs(REPO)
    assert REPO / "stages" / "train" in evaluate and REPO / "stages" / "sim" in evaluate
    assert REPO / "stages" / "decompose" not in stages["decompose"].code_dirs(REPO)[1:]


def test_shared_packages_version_exactly_the_stages_that_import_them():
    import stages
    from pipeline.imports import import_closure, package_modules

    for cls in _dexforge_stages().values():
        dirs = cls.code_dirs(REPO)
        pkg = cls.__module__.rpartition(".")[0]
        mods = import_closure(package_modules(pkg, REPO), REPO, ("stages",))
        used = {"/".join(m.split(".")[:2]) for m in mods}
        for shared in stages.SHARED_CODE:
            assert (REPO / shared in dirs) == (shared in used), (cls.name, shared)
    by_name = _dexforge_stages()
    # issue 24: a policy edit recomputes train and evaluate, never decompose or contacts
    assert REPO / "stages" / "policies" not in by_name["decompose"].code_dirs(REPO)
    assert REPO / "stages" / "policies" not in by_name["contacts"].code_dirs(REPO)
    assert REPO / "stages" / "policies" in by_name["train"].code_dirs(REPO)
    assert by_name["decompose"].code_dirs(REPO) == [REPO / "stages" / "decompose"]


def test_an_edit_of_an_unimported_shared_package_keeps_the_stage_code(tmp_path):
    import shutil

    from pipeline import artifacts

    repo = tmp_path / "repo"
    shutil.copytree(REPO / "stages", repo / "stages", ignore=shutil.ignore_patterns("__pycache__"))
    cls = _dexforge_stages()
    before = {n: artifacts.source_hash(c.code_dirs(repo)) for n, c in cls.items()}
    with open(repo / "stages" / "policies" / "tafonet.py", "a") as f:
        f.write("\n# an edit\n")
    after = {n: artifacts.source_hash(c.code_dirs(repo)) for n, c in cls.items()}
    changed = {n for n in cls if before[n] != after[n]}
    # they import it (composite through the compose and primitives readers, stabilize through
    # the compose environments)
    assert changed == {
        "train",
        "evaluate",
        "primitives",
        "held_policy",
        "stabilize",
        "compose",
        "composite",
    }


def test_an_asset_edit_recomputes_exactly_the_stages_that_read_the_asset(tmp_path):
    """The code version hashes the asset files a stage reads (Stage.asset_dirs): an edited
    fixture MJCF recomputes primitives (compose and composite follow through its artifact id),
    an edited hand every simulating stage, and nothing else."""
    import shutil

    repo = tmp_path / "repo"
    for d in ("stages", "pipeline", "assets"):
        shutil.copytree(REPO / d, repo / d, ignore=shutil.ignore_patterns("__pycache__"))
    cls = _dexforge_stages()
    assert {p.name for p in cls["primitives"].asset_dirs(repo)} == {"fixtures", "hands"}
    assert [p.name for p in cls["decompose"].asset_dirs(repo)] == ["objects"]
    assert repo / "assets" / "fixtures" not in cls["compose"].asset_dirs(repo)

    def codes() -> dict[str, str]:
        return {n: c.code_hash(repo) for n, c in cls.items()}

    before = codes()
    door = repo / "assets" / "fixtures" / "door" / "fixture.xml"
    door.write_text(door.read_text().replace('damping="0.15"', 'damping="0.2"'))
    after = codes()
    assert {n for n in cls if before[n] != after[n]} == {"primitives"}
    hand = next((repo / "assets" / "hands" / "dexforge_right").glob("*.xml"))
    hand.write_text(hand.read_text() + "\n<!-- an edit -->\n")
    hands = {n for n, c in cls.items() if repo / "assets" / "hands" in c.asset_dirs(repo)}
    assert {"contacts", "primitives", "evaluate", "composite"} <= hands
    assert "decompose" not in hands
    again = codes()
    assert {n for n in cls if after[n] != again[n]} == hands
    # the external chooser's mask file: an edited answer recomputes release (stabilize,
    # compose and composite follow through its artifact id) and the composite stage, which
    # rolls the file's masks out in its selector comparison
    choices = repo / "assets" / "mask_choices" / "llm.json"
    choices.write_text(
        choices.read_text().replace(
            '"PickStick/OpenDoor": "01001"', '"PickStick/OpenDoor": "01011"'
        )
    )
    assert '"PickStick/OpenDoor": "01011"' in choices.read_text()
    last = codes()
    assert {n for n in cls if again[n] != last[n]} == {"release", "composite"}
