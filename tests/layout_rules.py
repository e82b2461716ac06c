"""The layering rules tests/test_layout.py checks the ``stages`` tree by (AST only: nothing of
the checked tree is imported, so a synthetic tree in a temporary directory is checked alike).

- **Readers only.** A stage package (a subpackage of ``stages`` that is not shared code)
  imports from another stage package only its reader module, ``stages.<stage>.reader``; a
  shared domain package (``SHARED_CODE`` of ``stages/__init__.py``) imports no stage package
  at all, not even a reader.
- **No cycles.** No import cycle among the first-party modules (``stages`` and ``pipeline``):
  every ``import``/``from ... import`` statement counts, function-local ones included; ``from
  pkg import sub`` is an edge to the submodule ``pkg.sub`` (the package's ``__init__`` is then
  only run as its parent, which is no cycle).
- **No function-local imports** in ``stages`` but the deliberate ones of an allow-list (the
  module that imports, the module imported, and why).
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import NamedTuple

from pipeline.imports import module_file, package_modules

__all__ = [
    "ImportStmt",
    "cycles",
    "import_graph",
    "local_import_violations",
    "module_imports",
    "reader_violations",
    "shared_packages",
    "stage_packages",
]

READER = "reader"


class ImportStmt(NamedTuple):
    """One imported module of one import statement."""

    module: str  # the importing module
    target: str  # the absolute name of the module imported
    line: int
    local: bool  # inside a function body


def shared_packages(repo_root: Path, top: str = "stages") -> set[str]:
    """The shared domain packages (``stages.sim``, ...): the ``SHARED_CODE`` tuple of the top
    package's ``__init__.py`` (``"stages/sim"`` entries), read from its AST."""
    tree = ast.parse((repo_root / top / "__init__.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "SHARED_CODE" for t in node.targets
        ):
            paths = ast.literal_eval(node.value)
            return {p.replace("/", ".") for p in paths}
    raise ValueError(f"{top}/__init__.py declares no SHARED_CODE")


def stage_packages(repo_root: Path, top: str = "stages") -> set[str]:
    """Every other subpackage of the top package (a directory holding Python modules)."""
    shared = shared_packages(repo_root, top)
    out = set()
    for d in sorted((repo_root / top).iterdir()):
        if d.is_dir() and any(d.glob("*.py")) and f"{top}.{d.name}" not in shared:
            out.add(f"{top}.{d.name}")
    return out


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    parts = package.split(".")
    parts = parts[: len(parts) - (node.level - 1)]
    return ".".join([*parts, *([node.module] if node.module else [])])


def module_imports(module: str, repo_root: Path) -> list[ImportStmt]:
    """Every module one module imports, statement by statement: ``import a.b`` gives
    ``a.b``; ``from a import x`` gives ``a.x`` where that is a first-party module, else ``a``."""
    path = module_file(module, repo_root)
    if path is None:
        return []
    return list(_module_imports(module, path, path.stat().st_mtime_ns, repo_root))


@functools.lru_cache(maxsize=4096)
def _module_imports(
    module: str, path: Path, mtime_ns: int, repo_root: Path
) -> tuple[ImportStmt, ...]:
    tree = ast.parse(path.read_bytes(), filename=str(path))
    out: list[ImportStmt] = []

    def visit(node: ast.AST, local: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                out.extend(ImportStmt(module, a.name, child.lineno, local) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = _resolve(module, path, child)
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    is_module = alias.name != "*" and module_file(sub, repo_root) is not None
                    out.append(ImportStmt(module, sub if is_module else base, child.lineno, local))
            visit(child, inner)

    visit(tree, False)
    return tuple(dict.fromkeys(out))  # one entry per imported module of a statement


def _package_of(name: str, packages: Iterable[str]) -> str | None:
    return next((p for p in packages if name == p or name.startswith(p + ".")), None)


def reader_violations(repo_root: Path, top: str = "stages") -> list[str]:
    """``<file>:<line>: <module> imports <target> (...)`` for every import of another stage
    package's non-reader module, and every import of a stage package by shared code."""
    stages, shared = stage_packages(repo_root, top), shared_packages(repo_root, top)
    out = []
    for module in package_modules(top, repo_root):
        own = _package_of(module, stages | shared)
        if own is None:  # the top package itself (it registers the stages)
            continue
        for imp in module_imports(module, repo_root):
            target_pkg = _package_of(imp.target, stages)
            if target_pkg is None or target_pkg == own:
                continue
            where = f"{_relpath(module, repo_root)}:{imp.line}: {module} imports {imp.target}"
            if own in shared:
                out.append(f"{where} (shared code imports no stage; move it into shared code)")
            elif imp.target != f"{target_pkg}.{READER}":
                out.append(f"{where} (a stage imports only {target_pkg}.{READER} of another stage)")
    return out


def import_graph(repo_root: Path, tops: Iterable[str]) -> dict[str, set[str]]:
    """First-party module -> the first-party modules it imports (:func:`module_imports`)."""
    modules = {m for t in tops for m in package_modules(t, repo_root)}
    return {
        m: {i.target for i in module_imports(m, repo_root) if i.target in modules}
        for m in sorted(modules)
    }


def cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The import cycles of a graph: its strongly connected components of more than one
    module, and modules that import themselves (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1 or node in graph.get(node, ()):
                    found.append(sorted(comp))
    return sorted(found)


def local_import_violations(
    repo_root: Path, allowed: Mapping[tuple[str, str], str], top: str = "stages"
) -> list[str]:
    """Function-local imports of the top package's modules not in ``allowed`` (keys:
    (importing module, imported module))."""
    out = []
    for module in package_modules(top, repo_root):
        for imp in module_imports(module, repo_root):
            if imp.local and (module, imp.target) not in allowed:
                out.append(
                    f"{_relpath(module, repo_root)}:{imp.line}: {module} imports {imp.target} "
                    "inside a function (import it at the top, or allow-list it with the reason)"
                )
    return out


def _relpath(module: str, repo_root: Path) -> str:
    path = module_file(module, repo_root)
    return str(path.relative_to(repo_root)) if path is not None else module
