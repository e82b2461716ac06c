import json

import pytest

from pipeline import artifacts
from pipeline.errors import ArtifactError


def make_shard(root, index=0, count=1):
    tmp = artifacts.new_temp_dir(root, artifacts.shard_dir_name(index))
    (tmp / "a.txt").write_text("hello")
    (tmp / "sub").mkdir()
    (tmp / "sub" / "b.bin").write_bytes(b"\x00\x01")
    artifacts.write_manifest(
        tmp,
        stage="s",
        shard={"index": index, "count": count},
        params_hash="p",
        upstream=[],
        counts={},
    )
    final = root / artifacts.shard_dir_name(index)
    artifacts.publish_dir(tmp, final)
    return final


def test_manifest_lists_every_file(tmp_path):
    shard = make_shard(tmp_path)
    m = artifacts.verify_shard(shard)
    assert set(m["files"]) == {"a.txt", "sub/b.bin"}
    assert m["files"]["a.txt"]["size"] == 5
    assert len(m["artifact_id"]) == 32
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]


@pytest.mark.parametrize(
    "tamper, expect",
    [
        (lambda d: (d / "a.txt").write_text("HELLO"), "a.txt: sha256 differs"),
        (lambda d: (d / "a.txt").write_text("hello!"), "a.txt: size 6 differs"),
        (lambda d: (d / "sub" / "b.bin").unlink(), "b.bin: listed in the manifest but missing"),
        (lambda d: (d / "extra.txt").write_text("x"), "extra.txt: file not listed"),
        (lambda d: (d / "manifest.json").unlink(), "manifest.json: missing manifest"),
        (lambda d: (d / "manifest.json").write_text("{"), "unreadable manifest"),
    ],
)
def test_tampering_is_refused_naming_the_file(tmp_path, tamper, expect):
    shard = make_shard(tmp_path)
    tamper(shard)
    with pytest.raises(ArtifactError, match=expect):
        artifacts.verify_shard(shard)


def test_manifest_edit_breaks_artifact_id(tmp_path):
    shard = make_shard(tmp_path)
    m = json.loads((shard / "manifest.json").read_text())
    m["params_hash"] = "other"
    (shard / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ArtifactError, match="artifact id does not match"):
        artifacts.verify_shard(shard)


def test_verify_tree_requires_every_shard(tmp_path):
    make_shard(tmp_path, 0, 2)
    with pytest.raises(ArtifactError, match="shard-00001: shard missing"):
        artifacts.verify_tree(tmp_path)
    make_shard(tmp_path, 1, 2)
    assert len(artifacts.verify_tree(tmp_path)) == 2


def test_publish_replaces_old_and_stale_temp_cleanup(tmp_path):
    first = make_shard(tmp_path)
    old_id = artifacts.verify_shard(first)["artifact_id"]
    tmp = artifacts.new_temp_dir(tmp_path, "shard-00000")
    (tmp / "c.txt").write_text("new")
    artifacts.write_manifest(
        tmp, stage="s", shard={"index": 0, "count": 1}, params_hash="q", upstream=[], counts={}
    )
    artifacts.publish_dir(tmp, first)
    assert artifacts.verify_shard(first)["artifact_id"] != old_id
    dead = tmp_path / ".tmp-shard-00000-999999999-deadbeef"
    dead.mkdir()
    assert artifacts.clean_stale_temp_dirs(tmp_path) == 1
    assert not dead.exists()


def test_content_cache_roundtrip(tmp_path):
    cache = artifacts.ContentCache(tmp_path / "cache")
    src = tmp_path / "src"
    src.mkdir()
    (src / "x.txt").write_text("1")
    assert not cache.lookup("k", tmp_path / "dest")
    cache.store("k", src)
    assert cache.lookup("k", tmp_path / "dest")
    assert (tmp_path / "dest" / "x.txt").read_text() == "1"
    assert not (tmp_path / "dest" / ".complete").exists()
