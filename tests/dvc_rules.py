"""The rules tests/test_dvc_yaml.py checks dvc.yaml by, against the stage registry, the
stages' imports and params.yaml.

For every registered stage, the DVC stage that runs it must declare what its output is really
a function of, and nothing else:

- ``cmd``: ``python -m pipeline.stage NAME --strict`` (flags that change what runs, e.g.
  ``--set``, ``--data``, ``--profile``, are refused: DVC would record params and outs the run
  did not use); every registered stage has a DVC stage and every DVC stage runs one;
- ``deps``: ``pipeline`` and the ``stages/<pkg>`` directories of the stage's import closure
  (:mod:`pipeline.imports`, from the code), the ``assets/<dir>`` it reads
  (:meth:`pipeline.registry.Stage.asset_dirs`, which the code version hashes too) and
  ``data/<input>`` of every stage in ``inputs``. An unneeded dep fails too, not only a
  missing one: DVC reruns a stage when any dep changes, so a stage package the stage does not
  import reruns it for an identical output (contacts: 16.5 CPU-h on ``full``);
  the closure follows every static import, so an extra entry is really unused, and a warning
  would be read by nobody. A dep the code cannot show goes in :data:`UNSEEN_DEPS` with why;
- ``params``: exactly the sections of the stage's params hash (``upstream_closure``: the stage's
  own section and those of every stage it reads transitively; the manifest stores them);
- ``outs``/``metrics``: ``data/<stage>`` (persist) and ``metrics/<stage>.json`` (not cached);
- a ``matrix`` over shards has one entry per ``num_shards`` of params.yaml's default profile,
  writes ``data/<stage>/shard-${item.shard}``, and a ``--gather`` stage writes the metrics;
- plots under ``data/<stage>/shard-K/`` name a shard that exists (and for train, its model).

Adding a stage: register it, give it a params.yaml section, add its DVC stage by the rules
above; this test names each entry that is missing or extra.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

from pipeline import cli, registry
from pipeline.config import load_params
from pipeline.imports import code_units, import_closure, package_modules
from pipeline.runner import shard_range
from pipeline.upstream import load_configs, num_shards_of

REPO = Path(__file__).resolve().parents[1]
CMD_PREFIX = ["python", "-m", "pipeline.stage"]
#: run flags that leave what a stage computes alone
HARMLESS_FLAGS = {"strict", "workers", "executor", "traceback"}
#: deps that the code cannot show, per stage, with why
UNSEEN_DEPS: dict[str, dict[str, str]] = {}
#: stages that may list deps outside the repository (a source root params.yaml names)
EXTERNAL_SOURCES = {"decompose": "decompose.ycb_root (README: add it when source is ycb)"}
SHARD_ITEM = "${item.shard}"


def _dexforge_stages() -> dict[str, type[registry.Stage]]:
    """The stages package's stages (other tests may register toy stages in this process)."""
    registry.load_stage_package()
    return {n: c for n, c in registry.all_stages().items() if c.__module__.startswith("stages.")}


class Expected:
    """What the registry and the code say each stage's DVC entries must be."""

    def __init__(self) -> None:
        self.stages = _dexforge_stages()
        top = registry.DEFAULT_STAGES_PACKAGE
        self.params_sections = load_params(REPO / "params.yaml")
        self.configs = load_configs(self.params_sections, list(self.stages))
        self.code: dict[str, set[str]] = {}
        self.assets: dict[str, set[str]] = {}
        for name, cls in self.stages.items():
            package = cls.__module__.rpartition(".")[0]
            mods = import_closure(package_modules(package, REPO), REPO, (top, "pipeline"))
            self.code[name] = code_units(mods, {top: 2, "pipeline": 1})
            # Stage.asset_dirs: a stage package's assets are its own inputs (the stages
            # downstream read its artifact); a shared package's are read by every stage
            # importing the module. The runner hashes the same directories into the code
            # version, so dvc.yaml and the artifact ids rerun a stage for the same edits.
            self.assets[name] = {str(d.relative_to(REPO)) for d in cls.asset_dirs(REPO)}

    def deps(self, name: str) -> set[str]:
        cls = self.stages[name]
        return self.code[name] | self.assets[name] | {f"data/{up}" for up in cls.inputs}

    def params(self, name: str) -> set[str]:
        return set(registry.upstream_closure(name))

    def num_shards(self, name: str) -> int:
        return num_shards_of(self.configs[name])


def _entries(items: list[Any] | None) -> dict[str, dict[str, Any]]:
    """DVC's ``- path`` / ``- path: {opts}`` lists as {path: opts}."""
    out: dict[str, dict[str, Any]] = {}
    for item in items or []:
        if isinstance(item, str):
            out[item.rstrip("/")] = {}
        else:
            for path, opts in item.items():
                out[str(path).rstrip("/")] = dict(opts or {})
    return out


def _parse_cmd(where: str, cmd: str) -> tuple[Any, list[str]]:
    words = shlex.split(cmd)
    if words[:3] != CMD_PREFIX:
        return None, [f"{where}: cmd must start with `python -m pipeline.stage`, got `{cmd}`"]
    parser = cli.build_parser()
    try:
        args = parser.parse_args([w.replace(SHARD_ITEM, "0") for w in words[3:]])
    except SystemExit:
        return None, [f"{where}: cmd `{cmd}` does not parse (see the error above)"]
    defaults = parser.parse_args([])
    flags = {a.dest: a.option_strings[-1] for a in parser._actions if a.option_strings}
    flags.pop("help", None)
    changed = [d for d in flags if getattr(args, d) != getattr(defaults, d)]
    allowed = HARMLESS_FLAGS | ({"shard"} if SHARD_ITEM in cmd else set()) | {"gather"}
    problems = [
        f"{where}: cmd sets {flags[d]}, which runs something other than what deps/params/outs "
        f"declare; valid flags: --strict, --workers, --executor, --traceback"
        for d in changed
        if d not in allowed
    ]
    return args, problems


def _check_matrix(where: str, name: str, spec: dict[str, Any], exp: Expected) -> list[str]:
    matrix = spec["matrix"]
    problems = []
    if set(matrix) != {"shard"}:
        problems.append(f"{where}: matrix keys {sorted(matrix)}; valid: shard (one per shard)")
        return problems
    n = exp.num_shards(name)
    want = [f"{k:05d}" for k in range(n)]
    got = [str(v) for v in matrix["shard"]]
    if got != want:
        problems.append(
            f"{where}: matrix shard entries {got} != {want} "
            f"({name}.num_shards = {n} in params.yaml)"
        )
    if f"--shard {SHARD_ITEM}" not in spec.get("cmd", ""):
        problems.append(f"{where}: a shard matrix's cmd needs `--shard {SHARD_ITEM}`")
    return problems


def _check_outs(where: str, name: str, spec: dict[str, Any], sharded: bool) -> list[str]:
    out_dir = f"data/{name}/shard-{SHARD_ITEM}" if sharded else f"data/{name}"
    want_outs = {out_dir: {"persist": True}}
    want_metrics = {} if sharded else {f"metrics/{name}.json": {"cache": False}}
    problems = []
    for key, want in (("outs", want_outs), ("metrics", want_metrics)):
        got = _entries(spec.get(key))
        if got != want:
            problems.append(f"{where}: {key} {got or 'none'}; must be exactly {want or 'none'}")
    return problems


def _check_deps(where: str, name: str, got: set[str], want: set[str]) -> list[str]:
    unseen = set(UNSEEN_DEPS.get(name, {}))
    external = {d for d in got if d.startswith(("/", "..")) and name in EXTERNAL_SOURCES}
    return [f"{where}: deps miss '{d}' ({_why(d, name)})" for d in sorted(want - got)] + [
        f"{where}: deps list '{d}', which the stage neither imports, reads nor takes as input "
        f"(an edit there would rerun it for nothing); remove it, or add it to UNSEEN_DEPS "
        f"with why"
        for d in sorted(got - want - unseen - external)
    ]


def _why(dep: str, name: str) -> str:
    if dep.startswith("data/"):
        return f"'{dep[5:]}' is in {name}.inputs"
    if dep.startswith("assets/"):
        return "its code names it"
    return f"in the import closure of stages/{name}"


def _check_params(where: str, name: str, spec: dict[str, Any], exp: Expected) -> list[str]:
    got = set(_entries(spec.get("params")))
    want = exp.params(name)
    return [
        f"{where}: params miss section '{s}' (it enters {name}'s params hash: "
        f"upstream_closure = {registry.upstream_closure(name)})"
        for s in sorted(want - got)
    ] + [
        f"{where}: params list section '{s}', which {name}'s params hash does not include "
        f"(upstream_closure = {registry.upstream_closure(name)})"
        for s in sorted(got - want)
    ]


def _check_gather(where: str, name: str, spec: dict[str, Any], exp: Expected) -> list[str]:
    """A ``--gather`` stage after a shard matrix: reads every shard, writes the metrics."""
    shards = {f"data/{name}/shard-{k:05d}" for k in range(exp.num_shards(name))}
    deps = set(_entries(spec.get("deps")))
    problems = _check_deps(where, name, deps, exp.deps(name) | shards)
    problems += _check_params(where, name, spec, exp)
    metrics = _entries(spec.get("metrics"))
    want = {f"metrics/{name}.json": {"cache": False}}
    if metrics != want:
        problems.append(f"{where}: metrics {metrics or 'none'}; must be exactly {want}")
    gathers = exp.stages[name].gather is not registry.Stage.gather  # data/<stage>/gathered
    want_outs = {f"data/{name}/gathered"} if gathers else set()
    outs = set(_entries(spec.get("outs")))
    if outs != want_outs:
        problems.append(f"{where}: outs {sorted(outs)}; must be exactly {sorted(want_outs)}")
    return problems


def _check_plots(plots: list[Any] | None, exp: Expected) -> list[str]:
    problems = []
    for path in _entries(plots):
        m = re.fullmatch(r"data/(\w+)/shard-(\d{5})/(.+)", path)
        if not m:
            continue
        stage, k, rel = m.group(1), int(m.group(2)), m.group(3)
        if stage not in exp.stages or k >= exp.num_shards(stage):
            problems.append(f"plots: '{path}' names no shard of a stage in params.yaml")
            continue
        models = getattr(exp.configs[stage], "models", None)
        loss = re.fullmatch(r"plots/(\w+)_loss\.csv", rel)
        if models and loss:
            mine = models[slice(*shard_range(len(models), k, exp.num_shards(stage)))]
            if loss.group(1) not in mine:
                problems.append(f"plots: '{path}': shard {k} trains {list(mine)}")
    return problems


def dvc_problems(doc: dict[str, Any], exp: Expected) -> list[str]:
    """Every disagreement between a loaded dvc.yaml and the registry/code/params, one line each."""
    problems: list[str] = []
    runs: dict[str, list[str]] = {}
    for key, spec in (doc.get("stages") or {}).items():
        where = f"dvc.yaml stage '{key}'"
        args, bad = _parse_cmd(where, str(spec.get("cmd", "")))
        problems += bad
        if args is None:
            continue
        name = args.name
        if name not in exp.stages:
            valid = ", ".join(exp.stages)
            problems.append(f"{where}: cmd runs '{name}', not a registered stage; valid: {valid}")
            continue
        if args.gather:
            runs.setdefault(name, []).append("gather")
            problems += _check_gather(where, name, spec, exp)
            continue
        if key != name:
            problems.append(f"{where}: runs stage '{name}'; name the DVC stage '{name}'")
        if not args.strict:
            problems.append(f"{where}: cmd lacks --strict (every item stage runs strict)")
        sharded = "matrix" in spec
        runs.setdefault(name, []).append("shards" if sharded else "run")
        if sharded:
            problems += _check_matrix(where, name, spec, exp)
        problems += _check_deps(where, name, set(_entries(spec.get("deps"))), exp.deps(name))
        problems += _check_params(where, name, spec, exp)
        problems += _check_outs(where, name, spec, sharded)
    for name in exp.stages:
        kinds = sorted(runs.get(name, []))
        if kinds not in (["run"], ["gather", "shards"]):
            problems.append(
                f"dvc.yaml: registered stage '{name}' is run by {kinds or 'no DVC stage'}; "
                f"valid: one DVC stage, or a shard matrix and one --gather stage"
            )
    return problems + _check_plots(doc.get("plots"), exp)
