"""Stage base class and the registry stages add themselves to.

A stage is a class with a name, a config dataclass, the names of the stages it reads, and three
methods the runner calls:

- ``plan(cfg, upstream)`` returns the stage's global, deterministically ordered work items;
  the runner slices them into shards (contiguous blocks of the global list);
- ``process(item, ctx)`` does one item in a worker process and returns an :class:`ItemResult`;
  it may write files under ``ctx.out_dir`` (the shard's temporary directory);
- ``write_shard(results, ctx)`` runs in the main process with every item's result in global
  order and writes the shard-level files (tables, indexes) under ``ctx.out_dir``; items whose
  ``process`` raised are not among them (see :mod:`pipeline.failures`).

Stages never see the CLI, manifests or renames: the runner owns storage.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from pipeline.errors import UsageError
from pipeline.stage_types import (
    ItemContext,
    ItemResult,
    ShardContext,
    ShardOutput,
    UpstreamView,
    item_rng,
    item_seed,
)

__all__ = [
    "Stage",
    "ItemResult",
    "ItemContext",
    "ShardContext",
    "ShardOutput",
    "UpstreamView",
    "register",
    "get_stage",
    "get_config",
    "stage_module",
    "stage_inputs",
    "all_stages",
    "declare_shared_code",
    "load_stage_package",
    "item_rng",
    "item_seed",
]

STAGES_PACKAGE_ENV = "DEXFORGE_STAGES"
DEFAULT_STAGES_PACKAGE = "stages"


class Stage:
    """Base class of every stage. Subclasses set the class attributes and override methods."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    config: ClassVar[type]
    inputs: ClassVar[tuple[str, ...]] = ()
    outputs: ClassVar[str] = ""
    uses_cache: ClassVar[bool] = False
    #: Directories (relative to the repository) whose code shapes this stage's output, besides
    #: its own package, its input stages' packages and the shared code the stages package
    #: declares (:func:`declare_shared_code`): a change there makes a rerun recompute.
    code_paths: ClassVar[tuple[str, ...]] = ()
    #: Shard files (relative paths) that hold wall-clock measurements, e.g. a report table
    #: with a latency column: verified like every file but left out of the artifact id.
    timing_files: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def code_dirs(cls, repo_root: Path) -> list[Path]:
        """The code whose hash versions this stage's output: its package directory, the
        packages of its input stages (a stage reads its upstreams with their own readers, so
        a change there can change its output), those packages of the shared code the stages
        package declares (:func:`declare_shared_code`) that the stage's package really
        imports (transitively, :mod:`pipeline.imports`: an edit of a package the stage never
        imports does not recompute it), and its ``code_paths``; those that exist."""

        def package(stage: type[Stage]) -> Path:
            return Path(sys.modules[stage.__module__].__file__).resolve().parent

        dirs = [package(cls)]
        dirs += [_stage_package(n) for n in cls.inputs if n in _REGISTRY or n in _LAZY]
        imported = _imported_units(cls.__module__, repo_root)
        dirs += [repo_root / p for p in _SHARED_CODE if imported is None or p in imported]
        dirs += [repo_root / p for p in cls.code_paths]
        return [d for d in dict.fromkeys(dirs) if d.is_dir()]

    @classmethod
    def code_hash(cls, repo_root: Path) -> str:
        """The stage's code version: a hash of its :meth:`code_dirs` sources and of every file
        under its :meth:`asset_dirs` (:func:`pipeline.artifacts.source_hash`)."""
        from pipeline.artifacts import source_hash

        return source_hash(cls.code_dirs(repo_root), cls.asset_dirs(repo_root))

    @classmethod
    def asset_dirs(cls, repo_root: Path) -> list[Path]:
        """The asset directories (``assets/<dir>``) this stage's output is a function of: those
        that modules of its own package name as paths, and those named by the shared (non-stage)
        packages it imports (:func:`pipeline.imports.asset_dirs`). A directory only another
        stage's package names belongs to that stage: its artifact, which this stage reads,
        carries it. The runner hashes every file under them into the stage's code version, so
        an edited hand or fixture model recomputes the stage (dvc.yaml lists the same
        directories as deps; tests/test_dvc_yaml.py checks both agree)."""
        from pipeline.imports import stage_assets, stage_closure

        mods = stage_closure(cls.__module__, repo_root)
        if mods is None:
            return []
        stage_pkgs = {c.__module__.rpartition(".")[0] for c in _REGISTRY.values()}
        stage_pkgs |= {m.rpartition(".")[0] for m in _LAZY.values()}
        return stage_assets(cls.__module__.rpartition(".")[0], mods, stage_pkgs, repo_root)

    @classmethod
    def reads(cls, cfg: Any) -> tuple[str, ...]:
        """The inputs a run with ``cfg`` loads (verified upstream views): ``inputs`` unless a
        param switches between upstream artifacts, then the one it picks (the other need not
        exist). The graph (order, params hash, code version, dvc.yaml deps) is ``inputs``."""
        return cls.inputs

    def plan(
        self, cfg: Any, upstream: Mapping[str, UpstreamView], repo_root: Path
    ) -> Sequence[Any]:
        """Returns the global work items (picklable, deterministic order)."""
        raise NotImplementedError

    def input_fingerprint(self, items: Sequence[Any]) -> str:
        """A hash of the content of the inputs a shard's ``items`` are made from that params,
        code and upstream ids do not cover (files the items name, e.g. source meshes). The
        runner stores it in the manifest and recomputes a shard whose fingerprint changed.
        Default: '' (no such inputs)."""
        return ""

    def process(self, item: Any, ctx: ItemContext) -> ItemResult:
        """Processes one work item in a worker process."""
        raise NotImplementedError

    def item_cost(self, item: Any, cfg: Any) -> float:
        """The expected relative cost of one work item (any unit, the same for every item of
        the stage). The runner only schedules with it (:mod:`pipeline.shard_pool`: whole
        shards side by side, longest first); results never depend on it."""
        return 1.0

    def resources(self, cfg: Any) -> Mapping[str, float]:
        """What processing one item needs on a cluster: ``CPU`` cores, ``GPU`` devices, or a
        custom resource of the cluster's nodes. The Ray executor asks the cluster for them per
        item; local executors ignore them. Results never depend on them."""
        return {"CPU": 1.0}

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        """Writes shard-level files from the items' results (global order)."""
        accepted = sum(1 for r in results if r.accepted)
        return ShardOutput({"items": len(results), "accepted": accepted}, {})

    def item_key(self, item: Any, index: int) -> str:
        """A short name of a work item for messages about it (a failed item is named so)."""
        if isinstance(item, str | int):
            return str(item)
        text = " ".join(repr(item).split())
        return f"item {index} ({text[:77] + '...' if len(text) > 80 else text})"

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        """Stage-level metrics (for ``dvc metrics show``) from every shard's summary."""
        return {}

    def timing_metrics(self, timings: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        """Wall-clock metrics from every shard's :attr:`ShardOutput.timings`; merged (nested
        mappings key by key) into :meth:`metrics`' output in ``metrics/<stage>.json``."""
        return {}

    def gather(
        self,
        shard_dirs: Sequence[Path],
        cfg: Any,
        upstream: Mapping[str, UpstreamView],
        out_dir: Path,
        repo_root: Path | None = None,
    ) -> Mapping[str, Any] | None:
        """Optional stage-level outputs computed from every verified shard (tables over all
        shards, final choices), written under ``out_dir``; returns a JSON-ready summary.
        ``repo_root`` is the project root (as ``plan`` gets it), for paths relative to it.

        The runner calls it after a full run (or ``--gather``) and publishes ``out_dir`` as
        ``data/<stage>/gathered/`` with its own manifest. ``None`` (the default) gathers nothing.
        """
        return None

    def export_episode(
        self,
        shard_dirs: Sequence[Path],
        cfg: Any,
        upstream: Mapping[str, UpstreamView],
        episode: int,
        output: Path,
    ) -> Path:
        """Writes one stored episode as a log for people (``python -m pipeline.inspect``)."""
        raise UsageError(f"stage '{self.name}' stores no episodes to inspect")


_REGISTRY: dict[str, type[Stage]] = {}
_SHARED_CODE: tuple[str, ...] = ()
_LAZY: dict[str, str] = {}  # stage name -> module that registers it, imported when first asked
_CONFIG_REFS: dict[str, str] = {}  # stage name -> "module:Class" of its config class
_INPUTS: dict[str, tuple[str, ...]] = {}  # stage name -> its declared inputs


def declare_stages(stages: Mapping[str, str | tuple[str, ...]]) -> None:
    """Declares stages by name and the module that registers each (``{"train":
    "stages.train.stage"}``), imported only when the stage is first looked up, so one stage's
    run imports its own code (not every stage's libraries). A value may also name where the
    stage's config class lives and the stages it reads (``("stages.train.stage",
    "stages.train.config:TrainStageConfig", ("decompose", "contacts", "synthesize"))``):
    :func:`get_config` then imports only that module, so validating every section of
    params.yaml imports no stage's libraries, and :func:`upstream_closure` and code versions
    need no upstream stage's module. The registry refuses a stage whose ``config`` or
    ``inputs`` differ from its declaration. Called by the stages package."""
    for name, value in stages.items():
        module, config, inputs = (
            (value, None, None) if isinstance(value, str) else (*value, None)[:3]
        )
        _LAZY[name] = module
        _CONFIG_REFS.pop(name, None)
        _INPUTS.pop(name, None)
        if config is not None:
            if ":" not in config:
                raise ValueError(f"stage '{name}': config {config!r} is not 'module:Class'")
            _CONFIG_REFS[name] = config
        if inputs is not None:
            _INPUTS[name] = tuple(inputs)


def stage_names() -> list[str]:
    """Every registered or declared stage name (nothing imported)."""
    return sorted({*_REGISTRY, *_LAZY})


def declare_shared_code(*paths: str) -> None:
    """Declares directories (relative to the repository) of domain code that stages share:
    they are part of every stage's code version. Called by the stages package."""
    global _SHARED_CODE
    _SHARED_CODE = tuple(dict.fromkeys((*_SHARED_CODE, *paths)))


def register(cls: type[Stage]) -> type[Stage]:
    """Class decorator: adds a stage to the registry under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__qualname__} has no name")
    existing = _REGISTRY.get(cls.name)
    if existing is not None and existing.__qualname__ != cls.__qualname__:
        raise ValueError(f"stage '{cls.name}' registered twice ({existing.__qualname__})")
    _REGISTRY[cls.name] = cls
    return cls


def load_stage_package() -> None:
    """Imports the stages package (``$DEXFORGE_STAGES``, default ``stages``) so stages register."""
    importlib.import_module(os.environ.get(STAGES_PACKAGE_ENV, DEFAULT_STAGES_PACKAGE))


def all_stages() -> dict[str, type[Stage]]:
    """Registered stages in topological order (inputs before the stages that read them)."""
    order: list[str] = []
    seen: set[str] = set()

    def visit(name: str) -> None:
        if name in seen:
            return
        seen.add(name)
        for dep in _REGISTRY[name].inputs:
            if dep in _REGISTRY:
                visit(dep)
        order.append(name)

    for name in list(_LAZY):
        get_stage(name)
    for name in sorted(_REGISTRY):
        visit(name)
    return {name: _REGISTRY[name] for name in order}


def get_stage(name: str) -> type[Stage]:
    """Looks a stage up by name; an unknown name lists the valid ones."""
    if name not in _REGISTRY and name in _LAZY:
        importlib.import_module(_LAZY[name])
        if name not in _REGISTRY:
            raise UsageError(f"stage module {_LAZY[name]} registers no stage '{name}'")
        _check_declaration(name)
    if name not in _REGISTRY:
        valid = ", ".join(stage_names()) or "(none registered)"
        raise UsageError(f"unknown stage '{name}'; valid stages: {valid}")
    return _REGISTRY[name]


def stage_module(name: str) -> str:
    """The module that registers stage ``name`` (nothing imported); an unknown name is the
    same one-line error as :func:`get_stage`'s."""
    if name in _REGISTRY:
        return _REGISTRY[name].__module__
    if name in _LAZY:
        return _LAZY[name]
    valid = ", ".join(stage_names()) or "(none registered)"
    raise UsageError(f"unknown stage '{name}'; valid stages: {valid}")


def get_config(name: str) -> type:
    """A stage's config class. When the stages package declares where it lives
    (:func:`declare_stages`) and the stage is not imported yet, only that module is imported
    (not the stage's own libraries); otherwise it is the stage's ``config``."""
    ref = _CONFIG_REFS.get(name)
    if name in _REGISTRY or ref is None:
        return get_stage(name).config
    module, _, attr = ref.partition(":")
    cls = getattr(importlib.import_module(module), attr, None)
    if not isinstance(cls, type):
        raise UsageError(f"config module {module} defines no class {attr} (stage '{name}')")
    return cls


def stage_inputs(name: str) -> tuple[str, ...]:
    """The stages ``name`` reads: its ``inputs``, or its declared ones while it is not
    imported (:func:`declare_stages`)."""
    if name in _REGISTRY or name not in _INPUTS:
        return get_stage(name).inputs
    return _INPUTS[name]


def _stage_package(name: str) -> Path:
    """The package directory of a stage's module (importing only the package, when the stage
    is declared and not imported yet)."""
    if name in _REGISTRY:
        return Path(sys.modules[_REGISTRY[name].__module__].__file__).resolve().parent
    spec = importlib.util.find_spec(_LAZY[name])
    if spec is None or spec.origin is None:
        raise UsageError(f"stage module {_LAZY[name]} of stage '{name}' does not exist")
    return Path(spec.origin).resolve().parent


def _check_declaration(name: str) -> None:
    """A stage's declared config class and inputs must be its own (one source of truth)."""
    cls = _REGISTRY[name]
    ref = _CONFIG_REFS.get(name)
    actual = f"{cls.config.__module__}:{cls.config.__qualname__}"
    if ref is not None and actual != ref:
        raise UsageError(
            f"stage '{name}' is declared with config {ref}, but its config is {actual}"
        )
    inputs = _INPUTS.get(name)
    if inputs is not None and tuple(cls.inputs) != inputs:
        raise UsageError(
            f"stage '{name}' is declared with inputs {list(inputs)}, but its inputs are "
            f"{list(cls.inputs)}"
        )


def upstream_closure(name: str) -> list[str]:
    """The stage and every stage it transitively reads, in topological order."""
    out: list[str] = []

    def visit(n: str) -> None:
        for dep in stage_inputs(n):
            visit(dep)
        if n not in out:
            out.append(n)

    visit(name)
    return out


def _imported_units(module: str, repo_root: Path) -> set[str] | None:
    """Every ``/``-joined package path (``stages``, ``stages/sim``, ...) of the first-party
    modules the package of stage module ``module`` imports, transitively; None when that
    package is not source under ``repo_root`` (then every declared shared package counts)."""
    from pipeline.imports import stage_closure

    mods = stage_closure(module, repo_root)
    if mods is None:
        return None
    top = module.split(".")[0]
    mods = {m for m in mods if m.split(".")[0] == top}
    return {"/".join(m.split(".")[:k]) for m in mods for k in range(1, m.count(".") + 2)}
