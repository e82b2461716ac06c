"""The artifact store: shard directories with manifests, atomic publication, verification.

Layout of one stage's artifact::

    data/<stage>/shard-00000/manifest.json   one directory per shard
    data/<stage>/shard-00000/events.jsonl
    data/<stage>/shard-00000/...             the stage's files
    data/<stage>/.tmp-shard-00000-<pid>-<r>/ work in progress (never read; removed on failure)

A shard directory appears only by renaming a finished temporary directory, so a reader never
sees a partial shard. The manifest lists every other file in the directory with its size and
sha256; verification refuses a missing, extra, resized or modified file and names it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.code_version import code_version, source_hash
from pipeline.errors import ArtifactError
from pipeline.manifest_check import check_against_events, check_schema

__all__ = [
    "SCHEMA_VERSION",
    "MANIFEST",
    "EVENTS",
    "shard_dir_name",
    "sha256_file",
    "file_table",
    "write_manifest",
    "read_manifest",
    "verify_shard",
    "verify_tree",
    "publish_dir",
    "new_temp_dir",
    "clean_stale_temp_dirs",
    "code_version",
    "source_hash",
    "ContentCache",
    "write_json_atomic",
]

SCHEMA_VERSION = 2  # 2: the artifact id covers counts, params and summary
MANIFEST = "manifest.json"
EVENTS = "events.jsonl"
_TMP_PREFIX = ".tmp-"


def shard_dir_name(shard: int) -> str:
    """``shard-00003`` for shard 3."""
    return f"shard-{shard:05d}"


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def file_table(root: Path) -> dict[str, dict[str, Any]]:
    """{relative posix path: {size, sha256}} for every file under ``root`` but the manifest."""
    table = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if rel == MANIFEST:
            continue
        table[rel] = {"size": path.stat().st_size, "sha256": sha256_file(path)}
    return table


#: Manifest fields that describe *how* a shard was made, not *what* it holds: they are not
#: part of the artifact id (the code's identity enters through ``code_version.stage_code``).
NON_IDENTITY_FIELDS = ("artifact_id", "timings", "code_version", "failures", "files")


def identity_files(manifest: Mapping[str, Any]) -> dict[str, str]:
    """{path: sha256} of the files that define a shard's content: all but the events log and
    the stage's declared ``timing_files`` (which hold wall-clock measurements)."""
    skip = {EVENTS, *manifest.get("timing_files", ())}
    return {k: v["sha256"] for k, v in manifest["files"].items() if k not in skip}


def artifact_id(manifest: Mapping[str, Any]) -> str:
    """Content id of a shard: a pure function of its inputs, params, code and content.

    Covers every manifest field but :data:`NON_IDENTITY_FIELDS` (so ``counts``, ``params``,
    ``summary`` and ``rejected_by_reason`` are covered), the stage's code hash and the hashes of
    its content files; never wall-clock data, host names or paths of the run.
    """
    core = {k: v for k, v in manifest.items() if k not in NON_IDENTITY_FIELDS}
    core["stage_code"] = (manifest.get("code_version") or {}).get("stage_code", "")
    core["files"] = identity_files(manifest)
    text = json.dumps(core, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def write_manifest(root: Path, **fields: Any) -> dict[str, Any]:
    """Writes ``root/manifest.json`` listing every file in ``root``; returns the manifest."""
    manifest = {"schema_version": SCHEMA_VERSION, **fields, "files": file_table(root)}
    # the id is computed on what a reader will load (tuples as lists, numpy scalars as JSON)
    manifest = json.loads(json.dumps(manifest, sort_keys=True, default=str))
    manifest["artifact_id"] = artifact_id(manifest)
    write_json_atomic(root / MANIFEST, manifest)
    return manifest


def write_json_atomic(path: Path, obj: Any) -> None:
    """Writes JSON to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
    os.replace(tmp, path)


def read_manifest(root: Path) -> dict[str, Any]:
    """Reads a shard's manifest; a missing or unreadable one raises ArtifactError naming it."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise ArtifactError(f"{path}: missing manifest (artifact absent or incomplete)")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{path}: unreadable manifest ({exc})") from None
    for key in ("schema_version", "stage", "shard", "params_hash", "files"):
        if key not in manifest:
            raise ArtifactError(f"{path}: manifest lacks '{key}'")
    if manifest["schema_version"] != SCHEMA_VERSION:
        raise ArtifactError(
            f"{path}: schema version {manifest['schema_version']} is not the supported "
            f"version {SCHEMA_VERSION}; rerun the stage with --force"
        )
    return manifest


def verify_shard(root: Path) -> dict[str, Any]:
    """Checks a shard directory against its manifest; returns the manifest.

    Raises:
        ArtifactError: naming the first missing, extra, resized or modified file.
    """
    root = Path(root)
    if not root.is_dir():
        raise ArtifactError(f"{root}: artifact directory missing")
    manifest = read_manifest(root)
    check_schema(root / MANIFEST, manifest)
    listed = manifest["files"]
    present = {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}
    present.discard(MANIFEST)
    for rel in sorted(listed):
        path = root / rel
        if rel not in present:
            raise ArtifactError(f"{path}: listed in the manifest but missing")
        if path.stat().st_size != listed[rel]["size"]:
            raise ArtifactError(
                f"{path}: size {path.stat().st_size} differs from the manifest's "
                f"{listed[rel]['size']} (tampered or partial)"
            )
        if sha256_file(path) != listed[rel]["sha256"]:
            raise ArtifactError(f"{path}: sha256 differs from the manifest (tampered)")
    extra = sorted(present - set(listed))
    if extra:
        raise ArtifactError(f"{root / extra[0]}: file not listed in the manifest (tampered)")
    if manifest.get("artifact_id") != artifact_id(manifest):
        raise ArtifactError(f"{root / MANIFEST}: artifact id does not match its contents")
    check_against_events(root, manifest, EVENTS)
    return manifest


def verify_tree(root: Path) -> list[dict[str, Any]]:
    """Verifies a stage directory (every shard, all of 0..N-1 present) or one shard directory."""
    root = Path(root)
    if (root / MANIFEST).is_file():
        return [verify_shard(root)]
    if not root.is_dir():
        raise ArtifactError(f"{root}: no such artifact directory")
    shards = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("shard-"))
    if not shards:
        raise ArtifactError(f"{root}: no shard directories (the stage has not run)")
    manifests = [verify_shard(p) for p in shards]
    if (root / "gathered").is_dir():
        gathered = verify_shard(root / "gathered")
        by_index = sorted(manifests, key=lambda m: m["shard"]["index"])
        if [u.get("artifact_id") for u in gathered.get("upstream", [])] != [
            m["artifact_id"] for m in by_index
        ]:
            raise ArtifactError(
                f"{root / 'gathered' / MANIFEST}: gathered from other shards than those present "
                f"(stale); rerun `python -m pipeline.stage {gathered['stage']} --gather`"
            )
    counts = {m["shard"]["count"] for m in manifests}
    if len(counts) != 1:
        raise ArtifactError(
            f"{root}: shards from runs with different shard counts {sorted(counts)}"
        )
    (n,) = counts
    have = {m["shard"]["index"] for m in manifests}
    missing = sorted(set(range(n)) - have)
    if missing:
        raise ArtifactError(
            f"{root / shard_dir_name(missing[0])}: shard missing ({len(have)} of {n})"
        )
    return manifests


def new_temp_dir(stage_root: Path, final_name: str) -> Path:
    """A fresh temporary directory beside the final one (same filesystem: rename is atomic)."""
    stage_root.mkdir(parents=True, exist_ok=True)
    tmp = stage_root / f"{_TMP_PREFIX}{final_name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    return tmp


def clean_stale_temp_dirs(stage_root: Path) -> int:
    """Removes temporary directories left by processes that no longer run; returns how many."""
    if not stage_root.is_dir():
        return 0
    removed = 0
    for p in stage_root.iterdir():
        if not (p.is_dir() and p.name.startswith(_TMP_PREFIX)):
            continue
        try:
            pid = int(p.name.rsplit("-", 2)[-2])
        except (ValueError, IndexError):
            pid = -1
        if pid > 0 and pid != os.getpid() and _pid_alive(pid):
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed += 1
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def publish_dir(tmp: Path, final: Path) -> None:
    """Atomically replaces ``final`` with the finished ``tmp`` directory.

    The old ``final`` (if any) is first renamed aside and deleted only after the new one is in
    place, so an interruption never loses a complete artifact.
    """
    old = None
    if final.exists():
        old = final.with_name(f"{_TMP_PREFIX}old-{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def remove_dir(path: Path) -> None:
    """Deletes a published directory: renamed aside first (atomic), then removed."""
    aside = path.with_name(f"{_TMP_PREFIX}old-{path.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    os.replace(path, aside)
    shutil.rmtree(aside, ignore_errors=True)


class ContentCache:
    """A content-addressed directory cache: ``root/<key>/`` holds one finished result.

    Stages use it to skip recomputing an item whose inputs (content hash + params) are unchanged,
    even when the shard around it must be rebuilt. Each entry carries the size and sha256 of its
    files (in ``.complete``, written last); a restore checks them, and an entry that is corrupt,
    truncated or from before entries were checked is discarded (with a log line) so that the
    caller recomputes it. ``--force`` does not bypass the check: restores always verify.
    """

    MARKER = ".complete"

    def __init__(self, root: Path):
        self.root = Path(root)

    def _table(self, entry: Path) -> dict[str, dict[str, Any]]:
        return {
            p.relative_to(entry).as_posix(): {"size": p.stat().st_size, "sha256": sha256_file(p)}
            for p in sorted(entry.rglob("*"))
            if p.is_file() and p.relative_to(entry).as_posix() != self.MARKER
        }

    def _problem(self, entry: Path) -> str | None:
        """Why an entry cannot be trusted (None: it matches its recorded table)."""
        try:
            listed = json.loads((entry / self.MARKER).read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError):
            return "unverifiable (no file table)"
        present = {p.relative_to(entry).as_posix() for p in entry.rglob("*") if p.is_file()}
        present.discard(self.MARKER)
        for rel, meta in sorted(listed.items()):
            path = entry / rel
            if rel not in present:
                return f"missing {rel}"
            if path.stat().st_size != meta["size"]:
                size = path.stat().st_size
                return f"truncated or resized ({rel}: {size} bytes, stored {meta['size']})"
            if sha256_file(path) != meta["sha256"]:
                return f"corrupted ({rel}: sha256 differs)"
        extra = sorted(present - set(listed))
        return f"tampered (unlisted {extra[0]})" if extra else None

    def lookup(self, key: str, dest: Path) -> bool:
        """Copies the cached result for ``key`` into ``dest`` (created); False when absent or
        when the entry fails its check (then it is discarded)."""
        from pipeline.logging import info

        src = self.root / key
        if not (src / self.MARKER).is_file():
            return False
        problem = self._problem(src)
        if problem is not None:
            info(f"content cache {self.root}: entry {key} is {problem}; discarded, recomputing")
            self._discard(src)
            return False
        existed = Path(dest).exists()
        try:
            shutil.copytree(
                src, dest, dirs_exist_ok=True, ignore=shutil.ignore_patterns(self.MARKER)
            )
        except OSError:  # discarded by another process meanwhile: recompute
            if not existed:
                shutil.rmtree(dest, ignore_errors=True)
            return False
        return True

    def _discard(self, entry: Path) -> None:
        aside = self.root / f"{_TMP_PREFIX}bad-{entry.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            os.replace(entry, aside)
        except OSError:  # another process discarded or replaced it first
            return
        shutil.rmtree(aside, ignore_errors=True)

    def store(self, key: str, src: Path) -> None:
        """Stores a finished result directory under ``key`` (atomic; racing writers are fine)."""
        final = self.root / key
        if (final / self.MARKER).is_file() and self._problem(final) is None:
            return
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = self.root / f"{_TMP_PREFIX}{key}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        shutil.copytree(src, tmp)
        marker = {"files": self._table(tmp), "stored": time.time()}
        (tmp / self.MARKER).write_text(json.dumps(marker, sort_keys=True))
        if final.exists():  # an interrupted or a corrupt earlier store: safe to drop
            self._discard(final)
        try:
            os.replace(tmp, final)
        except OSError:  # another process stored it first
            shutil.rmtree(tmp, ignore_errors=True)
