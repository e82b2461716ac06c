"""The import closure of first-party code, from the source (``ast``; nothing is imported).

A stage's output can depend on every module its code imports, transitively. This module
computes that set statically, for code versions and for checking ``dvc.yaml``'s ``deps``:

    roots = package_modules("stages.<pkg>", root)          # the stage's own package
    modules = import_closure(roots, root, ("stages", "pipeline"))
    code_units(modules, {"stages": 2, "pipeline": 1})      # {"stages/<pkg>", "pipeline", ...}

What counts as an import: every ``import`` and ``from ... import`` statement anywhere in a
module (function-local ones, ``try`` blocks and ``if TYPE_CHECKING`` blocks included: a
superset is safe for versioning), relative imports resolved against the module's package,
``from pkg import name`` where ``name`` is a submodule, and the ``__init__`` of every package
above an imported module (Python runs them), except the ``__init__`` of a top-level package
(one named in ``top_packages``) when it is reached only as a parent: a top-level package's
``__init__`` may be a registry that imports every plug-in (the stages package registers every
stage there), which is not what a submodule's importer runs for its own sake. An explicit
``import top`` does follow it. Dynamic imports (``importlib.import_module``) are not seen.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path

__all__ = [
    "module_file",
    "package_modules",
    "imports_of",
    "import_closure",
    "code_units",
    "asset_literals",
    "module_assets",
    "asset_dirs",
    "stage_assets",
    "stage_closure",
]


def module_file(name: str, repo_root: Path) -> Path | None:
    """The source file of module ``name`` under ``repo_root`` (a package's ``__init__.py``),
    or None when it is not first-party source there."""
    base = repo_root.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def package_modules(package: str, repo_root: Path) -> list[str]:
    """Every module of ``package`` (its ``__init__``, if any, and all submodules, recursively),
    sorted."""
    pkg_dir = repo_root.joinpath(*package.split("."))
    if not pkg_dir.is_dir():  # a namespace package (no __init__.py) is a package too
        raise ValueError(f"{package}: not a package under {repo_root}")
    out = []
    for path in sorted(pkg_dir.rglob("*.py")):
        parts = path.relative_to(pkg_dir).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join((package, *parts)))
    return sorted(set(out))


@lru_cache(maxsize=4096)
def _parsed_imports(path: Path, mtime_ns: int) -> tuple[tuple[str, int, tuple[str, ...]], ...]:
    """(module, level, names) of every import statement in the file; names=() for ``import``."""
    tree = ast.parse(path.read_bytes(), filename=str(path))
    found: list[tuple[str, int, tuple[str, ...]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((alias.name, 0, ()) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            names = tuple(alias.name for alias in node.names)
            found.append((node.module or "", node.level, names))
    return tuple(found)


def imports_of(name: str, repo_root: Path) -> set[str]:
    """Absolute names of the modules module ``name`` imports (first-party or not; a
    ``from m import x`` gives ``m`` and, when it is a first-party submodule, ``m.x``)."""
    path = module_file(name, repo_root)
    if path is None:
        return set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for module, level, names in _parsed_imports(path, path.stat().st_mtime_ns):
        if level:
            anchor = package.split(".")
            anchor = anchor[: len(anchor) - (level - 1)] if level > 1 else anchor
            base = ".".join([*anchor, *([module] if module else [])])
        else:
            base = module
        if not names:
            out.add(base)
            continue
        if base:
            out.add(base)
        for n in names:
            sub = f"{base}.{n}" if base else n
            if n != "*" and module_file(sub, repo_root) is not None:
                out.add(sub)
    return out


def import_closure(roots: Iterable[str], repo_root: Path, top_packages: Iterable[str]) -> set[str]:
    """Every first-party module reachable from ``roots`` by imports (the roots included).

    Args:
        roots: absolute module names to start from.
        repo_root: the directory the top-level packages live in.
        top_packages: the first-party top-level package names to follow (e.g. ``stages``,
            ``pipeline``); imports of anything else are not followed.
    """
    tops = set(top_packages)
    seen: set[str] = set()
    todo = [r for r in roots]
    while todo:
        name = todo.pop()
        if name in seen or name.split(".")[0] not in tops:
            continue
        if module_file(name, repo_root) is None:
            continue
        seen.add(name)
        parts = name.split(".")
        # the packages above it run first; a top-level package's __init__ only when imported
        todo.extend(".".join(parts[:k]) for k in range(2, len(parts)))
        todo.extend(imports_of(name, repo_root))
    return seen


def code_units(modules: Iterable[str], depth: Mapping[str, int]) -> set[str]:
    """The directories (``/``-joined, relative to the repository) the modules lie in, cut at
    ``depth[top]`` components for each top-level package: ``{"stages": 2, "pipeline": 1}``
    maps ``stages.sim.scene`` to ``stages/sim`` and ``pipeline.registry`` to ``pipeline``. A
    module shallower than its depth (``stages`` itself) maps to no unit."""
    out: set[str] = set()
    for name in modules:
        parts = name.split(".")
        d = depth.get(parts[0])
        if d is not None and len(parts) >= d:
            out.add("/".join(parts[:d]))
    return out


def asset_literals(node: ast.AST) -> set[str]:
    """The ``assets/<dir>`` a syntax node names as a path: a string constant
    ``"assets/<dir>[/...]"`` or a path join ``... / "assets" / "<dir>"`` (docstrings and help
    texts do not match the first form: it must be the whole constant)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        m = re.fullmatch(r"assets/([\w.-]+)(/\S*)?", node.value)
        return {f"assets/{m.group(1)}"} if m else set()
    if not (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div)):
        return set()
    leaves: list[ast.AST] = []  # the operands of a chain a / b / c, left to right
    while isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
        leaves.insert(0, node.right)
        node = node.left
    leaves.insert(0, node)
    values = [n.value if isinstance(n, ast.Constant) else None for n in leaves]
    return {
        f"assets/{b}"
        for a, b in zip(values, values[1:], strict=False)
        if a == "assets" and isinstance(b, str)
    }


@lru_cache(maxsize=4096)
def _file_assets(path: Path, mtime_ns: int) -> frozenset[str]:
    tree = ast.parse(path.read_bytes(), filename=str(path))
    return frozenset().union(*(asset_literals(node) for node in ast.walk(tree)))


def module_assets(name: str, repo_root: Path) -> frozenset[str]:
    """The ``assets/<dir>`` module ``name``'s source names (:func:`asset_literals`)."""
    path = module_file(name, repo_root)
    if path is None:
        return frozenset()
    return _file_assets(path, path.stat().st_mtime_ns)


def asset_dirs(modules: Iterable[str], repo_root: Path) -> dict[str, set[str]]:
    """``assets/<dir>`` named by the modules, mapped to the packages (``top.<pkg>``) whose
    modules name them."""
    found: dict[str, set[str]] = {}
    for name in modules:
        for d in module_assets(name, repo_root):
            found.setdefault(d, set()).add(".".join(name.split(".")[:2]))
    return found


def stage_assets(
    package: str, modules: Iterable[str], stage_packages: Iterable[str], repo_root: Path
) -> list[Path]:
    """The asset directories a stage of ``package`` reads, given its import closure
    ``modules``: those its own package names, and those named by packages that are not a
    stage's (``stage_packages``: another stage's assets come with that stage's artifact);
    the existing ones, sorted."""
    top = package.split(".")[0]
    stages = {p for p in stage_packages if p.split(".")[0] == top}
    found = [
        d
        for d, pkgs in sorted(asset_dirs(modules, repo_root).items())
        if package in pkgs or pkgs - stages
    ]
    return [repo_root / d for d in found if (repo_root / d).is_dir()]


def stage_closure(module: str, repo_root: Path) -> set[str] | None:
    """The first-party modules the package of stage module ``module`` imports, transitively
    (its top-level package and ``pipeline``); None when that package is not source under
    ``repo_root``."""
    package = module.rpartition(".")[0]
    if not package:
        return None
    try:
        roots = package_modules(package, repo_root)
    except ValueError:
        return None
    return import_closure(roots, repo_root, (module.split(".")[0], "pipeline"))
