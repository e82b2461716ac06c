"""Layering of ``stages/`` (rules in tests/layout_rules.py; AST only, nothing is imported):
stages talk through readers only, no import cycles, no function-local imports but deliberate
ones. The synthetic trees below check that each rule catches what it is for."""

from __future__ import annotations

from pathlib import Path
from textwrap import dedent

import pytest

from tests.layout_rules import (
    cycles,
    import_graph,
    local_import_violations,
    module_imports,
    reader_violations,
    stage_packages,
)

REPO = Path(__file__).resolve().parents[1]

#: (importing module, imported module) -> why the import is inside a function
LOCAL_IMPORTS: dict[tuple[str, str], str] = {
    ("stages.sim.tactile", "stages.sim.tactile_kernel"): (
        "numba compiles the kernel when the module is imported, and an ImportError (no numba) "
        "must fall back to the numpy backend"
    ),
    ("stages.sim.mcap.scene", "fast_simplification"): (
        "only large (visual) meshes are simplified; most MCAP scenes never need it"
    ),
    ("stages.evaluate.methods", "stages.train.reader"): (
        "evaluate's config imports the method table; the cloud sampler's trimesh (~1 s) must not "
        "load when a run of any stage validates every params.yaml section"
    ),
}


def test_stages_import_other_stages_only_through_their_readers():
    assert reader_violations(REPO) == []


def test_every_stage_read_by_another_has_a_reader():
    read = {
        i.target.rpartition(".")[0]
        for pkg in stage_packages(REPO)
        for m in import_graph(REPO, [pkg])
        for i in module_imports(m, REPO)
        if i.target.endswith(".reader")
    }
    assert read, "no stage reads another through a reader"
    for pkg in read:
        assert (REPO / pkg.replace(".", "/") / "reader.py").is_file(), pkg


def test_first_party_modules_have_no_import_cycle():
    assert cycles(import_graph(REPO, ["stages", "pipeline"])) == []


def test_function_local_imports_are_the_allow_listed_ones():
    assert local_import_violations(REPO, LOCAL_IMPORTS) == []
    present = {
        (i.module, i.target)
        for m in import_graph(REPO, ["stages"])
        for i in module_imports(m, REPO)
        if i.local
    }
    stale = sorted(set(LOCAL_IMPORTS) - present)
    assert stale == [], f"allow-listed imports that are gone (remove them): {stale}"


# --- the rules catch real violations (a synthetic tree per case) ---------------------------

BASE = {
    "stages/__init__.py": 'SHARED_CODE = ("stages/shared",)\n',
    "stages/shared/__init__.py": "",
    "stages/shared/geometry.py": "import math\n",
    "stages/up/__init__.py": "",
    "stages/up/reader.py": "from stages.up.table import read\n",
    "stages/up/table.py": "def read():\n    return 1\n",
    "stages/down/__init__.py": "",
    "stages/down/stage.py": (
        "from stages.up.reader import read\nfrom stages.shared import geometry\n"
    ),
    "pipeline/__init__.py": "",
}

CASES = {
    "a stage imports another stage's internals": (
        {"stages/down/work.py": "from stages.up.table import read\n"},
        "reader",
        "stages.down.work imports stages.up.table",
    ),
    "a stage imports another stage's internals as a submodule": (
        {"stages/down/work.py": "from stages.up import table\n"},
        "reader",
        "stages.down.work imports stages.up.table",
    ),
    "a function-local import of another stage's internals": (
        {"stages/down/work.py": "def f():\n    import stages.up.table\n"},
        "reader",
        "stages.down.work imports stages.up.table",
    ),
    "shared code imports a stage's reader": (
        {"stages/shared/geometry.py": "from stages.up.reader import read\n"},
        "reader",
        "stages.shared.geometry imports stages.up.reader",
    ),
    "two modules import each other": (
        {
            "stages/up/table.py": "from stages.up import other\n",
            "stages/up/other.py": "def g():\n    from stages.up.table import read\n",
        },
        "cycle",
        "stages.up.other",
    ),
    "a relative import closes a cycle": (
        {
            "stages/up/table.py": "from .other import x\n",
            "stages/up/other.py": "from . import table\nx = 1\n",
        },
        "cycle",
        "stages.up.table",
    ),
    "a function-local import": (
        {"stages/down/work.py": "def f():\n    import json\n    return json\n"},
        "local",
        "stages.down.work imports json inside a function",
    ),
}


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in {**BASE, **files}.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(dedent(text))
    return root


def _found(root: Path, rule: str, allowed=None) -> list[str]:
    if rule == "reader":
        return reader_violations(root)
    if rule == "cycle":
        return [" -> ".join(c) for c in cycles(import_graph(root, ["stages", "pipeline"]))]
    return local_import_violations(root, allowed or {})


@pytest.mark.parametrize("case", list(CASES))
def test_each_rule_catches_its_violation(tmp_path, case):
    files, rule, expected = CASES[case]
    clean = _tree(tmp_path / "clean", {})
    assert _found(clean, rule) == []  # the base tree is clean under every rule
    found = _found(_tree(tmp_path / "bad", files), rule)
    assert any(expected in f for f in found), found


def test_a_reader_import_and_an_allow_listed_local_import_pass(tmp_path):
    root = _tree(
        tmp_path,
        {
            "stages/down/work.py": "from stages.up import reader\n"
            "def f():\n    import torch\n    return torch, reader\n",
        },
    )
    assert reader_violations(root) == []
    assert local_import_violations(root, {("stages.down.work", "torch"): "heavy"}) == []
    assert local_import_violations(root, {})  # without the entry it is reported
