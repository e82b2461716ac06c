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


def test_shared_domain_packages_are_in_every_code_version():
    import stages

    for cls in _dexforge_stages().values():
        dirs = cls.code_dirs(REPO)
        for shared in stages.SHARED_CODE:
            assert REPO / shared in dirs, (cls.name, shared)
