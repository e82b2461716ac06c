"""Content-cache entries are verified on restore (pipeline.artifacts.ContentCache)."""

import json

import pytest

from pipeline import artifacts
from pipeline.runner import run_stage
from tests.pipeline.test_runner import spec


def stored(tmp_path):
    cache = artifacts.ContentCache(tmp_path / "cache")
    src = tmp_path / "src"
    (src / "sub").mkdir(parents=True)
    (src / "x.txt").write_text("12345")
    (src / "sub" / "y.bin").write_bytes(b"\x00" * 100)
    cache.store("k", src)
    return cache, cache.root / "k"


@pytest.mark.parametrize(
    "damage, why",
    [
        (lambda e: (e / "x.txt").write_text("12346"), "corrupted (x.txt: sha256 differs)"),
        (
            lambda e: (e / "sub" / "y.bin").write_bytes(b"\x00" * 10),
            "truncated or resized (sub/y.bin",
        ),
        (lambda e: (e / "x.txt").unlink(), "missing x.txt"),
        (lambda e: (e / "z.txt").write_text("?"), "tampered (unlisted z.txt)"),
        (lambda e: (e / ".complete").write_text("1735000000.0"), "unverifiable"),  # an old entry
    ],
)
def test_a_damaged_entry_is_discarded_with_a_log_line(tmp_path, capsys, damage, why):
    cache, entry = stored(tmp_path)
    assert cache.lookup("k", tmp_path / "ok")
    damage(entry)
    assert not cache.lookup("k", tmp_path / "dest")
    assert f"entry k is {why}" in capsys.readouterr().err
    assert not entry.exists() and not (tmp_path / "dest").exists()
    cache.store("k", tmp_path / "src")  # recomputed and stored again: restorable
    assert cache.lookup("k", tmp_path / "again")
    assert (tmp_path / "again" / "x.txt").read_text() == "12345"


def test_store_replaces_a_corrupt_entry(tmp_path):
    cache, entry = stored(tmp_path)
    (entry / "x.txt").write_text("bad")
    cache.store("k", tmp_path / "src")
    assert cache.lookup("k", tmp_path / "dest")
    assert (tmp_path / "dest" / "x.txt").read_text() == "12345"
    assert json.loads((entry / ".complete").read_text())["files"]["x.txt"]["size"] == 5


def test_a_run_recomputes_a_corrupted_entry_also_with_force(toy, tmp_path, capsys):
    first = run_stage(spec(toy, tmp_path, set={"cached": True}))[0]
    values = json.loads((first.path / "values.json").read_text())
    entry = tmp_path / ".cache" / "toy_numbers" / "item-3-0-uniform-1.0"
    (entry / "value.txt").write_text("0.5")  # same size class, other content
    (tmp_path / ".cache" / "toy_numbers" / "item-4-0-uniform-1.0" / "value.txt").write_text("")
    capsys.readouterr()
    again = run_stage(spec(toy, tmp_path, set={"cached": True}, force=True))[0]
    err = capsys.readouterr().err
    assert "entry item-3-0-uniform-1.0 is" in err and "entry item-4-0-uniform-1.0 is" in err
    assert json.loads((again.path / "values.json").read_text()) == values
    assert again.manifest["artifact_id"] == first.manifest["artifact_id"]
