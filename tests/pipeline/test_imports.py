"""The static import closure (pipeline.imports) on a tiny source tree built here."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.imports import code_units, import_closure, imports_of, package_modules

TREE = {
    # the top-level package's __init__ imports everything (like stages/__init__.py)
    "top/__init__.py": "import top.everything\n",
    "top/everything.py": "import top.d.unused\n",
    "top/a/__init__.py": "from .x import f\n",
    "top/a/x.py": "import numpy\nfrom top.b import y\nfrom top.c import z, VALUE\ndef f(): pass\n",
    "top/a/lazy.py": "def g():\n    try:\n        from ..e import deep\n    except ImportError:\n"
    "        pass\n",
    "top/b/y.py": "from other.w import q\n",  # top.b: a namespace package (no __init__)
    "top/c/__init__.py": "VALUE = 1\n",
    "top/c/z.py": "from . import helper\n",
    "top/c/helper.py": "",
    "top/d/__init__.py": "",
    "top/d/unused.py": "",
    "top/e/__init__.py": "",
    "top/e/deep.py": "import top\n",
    "other/__init__.py": "",
    "other/w.py": "q = 1\n",
}


@pytest.fixture()
def root(tmp_path: Path) -> Path:
    for rel, text in TREE.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


def test_package_modules_lists_every_module_of_a_package(root):
    assert package_modules("top.a", root) == ["top.a", "top.a.lazy", "top.a.x"]
    assert package_modules("top.b", root) == ["top.b.y"]  # namespace package: no __init__
    with pytest.raises(ValueError, match="top.nope: not a package"):
        package_modules("top.nope", root)


def test_imports_resolve_relative_and_submodule_names(root):
    assert imports_of("top.a", root) == {"top.a.x"}
    # `from top.c import z, VALUE`: z is a module, VALUE an attribute of top.c
    assert imports_of("top.a.x", root) == {"numpy", "top.b", "top.b.y", "top.c", "top.c.z"}
    assert imports_of("top.c.z", root) == {"top.c", "top.c.helper"}
    # a function-local, level-2 relative import inside try/except
    assert imports_of("top.a.lazy", root) == {"top.e", "top.e.deep"}


def test_closure_follows_first_party_imports_and_parent_packages(root):
    closure = import_closure(["top.a.x"], root, ["top"])
    assert closure == {"top.a", "top.a.x", "top.b.y", "top.c", "top.c.z", "top.c.helper"}
    # other.* is not a followed package; the root package's __init__ (an aggregator) is not
    # run for its submodules' sake
    assert "other.w" in import_closure(["top.a.x"], root, ["top", "other"])
    assert not {"top", "top.everything", "top.d.unused"} & closure


def test_an_explicit_import_of_the_top_package_follows_its_init(root):
    closure = import_closure(package_modules("top.a", root), root, ["top"])
    assert {"top.e.deep", "top", "top.everything", "top.d", "top.d.unused"} <= closure


def test_code_units_cut_module_names_at_a_depth_per_package(root):
    modules = {"top", "top.a.x", "top.c", "top.c.z", "other.w", "numpy.linalg"}
    assert code_units(modules, {"top": 2, "other": 1}) == {"top/a", "top/c", "other"}
