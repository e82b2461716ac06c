"""Stages are imported when first looked up: a stage's run imports its own and its upstreams'
code, not every stage's libraries, and its code version is the same either way."""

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
    # release reads decompose, contacts, held_states and held_policy (their stage modules load
    # for the code version), never train's or evaluate's; contacts (it reads decompose) no torch
    assert "stages.release.stage" in got["lazy"]
    assert not {"stages.train.stage", "stages.evaluate.stage"} & set(got["lazy"])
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
