"""Stages are imported when first looked up: a stage's run imports its own code (configs and
the upstream closure come from the declarations), not every stage's libraries, and its code
version is the same either way."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
from pathlib import Path
from pipeline import registry
registry.load_stage_package()
registry.get_stage("contacts")
torch = "torch" in sys.modules
cls = registry.get_stage("release")
lazy = sorted(m for m in sys.modules if m.startswith("stages.") and m.endswith(".stage"))
dirs = [str(d) for d in cls.code_dirs(Path.cwd())]

registry.all_stages()
dirs_all = [str(d) for d in cls.code_dirs(Path.cwd())]
print(json.dumps({"lazy": lazy, "torch": torch, "dirs": dirs,
                  "dirs_all": dirs_all, "names": registry.stage_names()}))
"""


def test_a_stage_lookup_imports_only_that_stage_and_its_upstreams():
    out = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=REPO, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    # release reads decompose, contacts, held_states and held_policy: its code version takes
    # their packages from the declarations, so no upstream stage module loads (nor train's or
    # evaluate's); contacts (it reads decompose) no torch
    assert got["lazy"] == ["stages.contacts.stage", "stages.release.stage"]
    assert got["torch"] is False
    assert got["dirs"] == got["dirs_all"]  # same code version inputs whatever else is loaded
    assert {"decompose", "release", "train", "evaluate"} <= set(got["names"])


def test_a_declared_module_that_registers_no_such_stage_is_a_one_line_error(monkeypatch):
    import pytest

    from pipeline import registry
    from pipeline.errors import UsageError

    monkeypatch.setitem(registry._LAZY, "not_a_stage", "pipeline.errors")  # registers nothing
    with pytest.raises(UsageError, match="pipeline.errors registers no stage 'not_a_stage'"):
        registry.get_stage("not_a_stage")
    with pytest.raises(UsageError, match="unknown stage 'nope'; valid stages: .*not_a_stage"):
        registry.get_stage("nope")  # lists names without importing (no recursion)


def test_stage_module_names_the_module_without_importing_it(monkeypatch):
    import pytest

    from pipeline import registry
    from pipeline.errors import UsageError

    registry.load_stage_package()
    monkeypatch.setitem(registry._LAZY, "probe_only", "no.such.module")  # never imported
    assert registry.stage_module("probe_only") == "no.such.module"
    assert registry.stage_module("train") == "stages.train.stage"
    with pytest.raises(UsageError, match="unknown stage 'nope'; valid stages: .*probe_only"):
        registry.stage_module("nope")


CONFIG_PROBE = """
import json, sys
from pipeline import registry
from pipeline.upstream import load_configs
registry.load_stage_package()
names = registry.stage_names()
configs = load_configs({}, names)  # every section validated, as the CLI does before any run
heavy = sorted(m for m in sys.modules
               if m.split(".")[0] in ("torch", "rsl_rl", "trimesh", "coacd", "tensordict")
               or m == "scipy.stats" or m.startswith("scipy.stats."))
stage_modules = sorted(m for m in sys.modules if m.startswith("stages.") and m.endswith(".stage"))
closure = registry.upstream_closure("composite")
stage_modules += sorted(m for m in sys.modules if m.startswith("stages.") and m.endswith(".stage"))
declared = {n: registry.get_config(n) for n in names}
inputs = {n: registry.stage_inputs(n) for n in names}
same = {n: declared[n] is registry.get_stage(n).config and inputs[n] == registry.get_stage(n).inputs
        for n in names}
print(json.dumps({"names": names, "heavy": heavy, "stage_modules": stage_modules,
                  "same": same, "closure": closure,
                  "built": {n: type(c).__name__ for n, c in configs.items()},
                  "declared": {n: c.__name__ for n, c in declared.items()}}))
"""


def test_validating_every_section_imports_no_stage_and_no_heavy_library():
    out = subprocess.run(
        [sys.executable, "-c", CONFIG_PROBE], cwd=REPO, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(got["names"]) >= 11 and {"decompose", "compose", "composite"} <= set(got["names"])
    assert got["stage_modules"] == []  # only the config modules were imported
    assert got["closure"][0] == "decompose" and got["closure"][-1] == "composite"
    assert {"held_policy", "release", "compose"} <= set(got["closure"])
    assert not {"train", "evaluate"} & set(got["closure"])
    assert got["heavy"] == []  # no torch, rsl_rl, trimesh, coacd, scipy.stats
    # one source of truth: the declared config class and inputs are the stage's own
    assert got["same"] == {n: True for n in got["names"]}
    assert got["built"] == got["declared"]


def test_a_typo_in_another_stages_section_fails_a_run_at_once(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("composite:\n  episodez: 3\n")
    out = subprocess.run(
        [sys.executable, "-m", "pipeline.stage", "decompose", "--params", str(params)]
        + ["--data", str(tmp_path / "data")],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0
    assert out.stderr.strip().splitlines() == [
        "error: unknown key 'composite.episodez'; valid keys in 'composite': chunk_size, "
        "mcap_methods, mcap_pairs, methods, num_shards, pairs, rollouts_per_seed, seed, seeds, "
        "selectors"
    ]
    assert not (tmp_path / "data").exists()  # nothing written


def _probe_package(tmp_path, monkeypatch, config_ref: str) -> None:
    """A stage package declaring stage 'probe' (module probe_stage) with ``config_ref``."""
    from pipeline import registry

    (tmp_path / "probe_cfg.py").write_text(
        "from dataclasses import dataclass\n"
        "@dataclass(frozen=True)\nclass ProbeConfig:\n    seed: int = 0\n"
        "@dataclass(frozen=True)\nclass OtherConfig:\n    seed: int = 0\n"
    )
    (tmp_path / "probe_stage.py").write_text(
        "from pipeline.registry import Stage, register\n"
        "from probe_cfg import ProbeConfig\n"
        "@register\nclass Probe(Stage):\n    name = 'probe'\n    config = ProbeConfig\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(registry, "_LAZY", dict(registry._LAZY))
    monkeypatch.setattr(registry, "_CONFIG_REFS", dict(registry._CONFIG_REFS))
    for m in ("probe_cfg", "probe_stage"):
        monkeypatch.delitem(sys.modules, m, raising=False)
    monkeypatch.setattr(registry, "_INPUTS", dict(registry._INPUTS))
    registry.declare_stages({"probe": ("probe_stage", config_ref, ())})


def test_get_config_imports_only_the_declared_config_module(tmp_path, monkeypatch):
    from pipeline import registry

    _probe_package(tmp_path, monkeypatch, "probe_cfg:ProbeConfig")
    cls = registry.get_config("probe")
    assert cls.__name__ == "ProbeConfig" and "probe_stage" not in sys.modules
    assert registry.get_stage("probe").config is cls
    assert registry.get_config("probe") is cls  # now the registered stage's own
    assert registry.stage_inputs("probe") == () and registry.upstream_closure("probe") == ["probe"]


def test_a_declared_config_that_is_not_the_stages_config_is_a_one_line_error(tmp_path, monkeypatch):
    import pytest

    from pipeline import registry
    from pipeline.errors import UsageError

    _probe_package(tmp_path, monkeypatch, "probe_cfg:OtherConfig")
    with pytest.raises(UsageError, match="declared with config probe_cfg:OtherConfig, but its "):
        registry.get_stage("probe")
    monkeypatch.setitem(registry._CONFIG_REFS, "probe", "probe_cfg:ProbeConfig")
    monkeypatch.setitem(registry._INPUTS, "probe", ("decompose",))
    monkeypatch.delitem(registry._REGISTRY, "probe")
    monkeypatch.delitem(sys.modules, "probe_stage")
    with pytest.raises(UsageError, match=r"declared with inputs \['decompose'\], but its inputs"):
        registry.get_stage("probe")
    monkeypatch.setitem(registry._CONFIG_REFS, "probe", "probe_cfg:Nope")
    monkeypatch.delitem(registry._REGISTRY, "probe")
    with pytest.raises(UsageError, match="probe_cfg defines no class Nope"):
        registry.get_config("probe")
