"""Code versions: the hash of a stage's sources and of the asset files it reads, and the
package/commit/host record a manifest carries (re-exported by :mod:`pipeline.artifacts`)."""

from __future__ import annotations

import hashlib
import socket
import subprocess
from collections.abc import Iterable
from pathlib import Path

__all__ = ["code_version", "source_hash"]


def source_hash(roots: Iterable[Path], assets: Iterable[Path] = ()) -> str:
    """sha256 (16 hex) of every .py file under ``roots`` and every file under ``assets`` (model
    files, meshes: what the code reads as data): relative paths and contents. Without assets
    it is the hash of the sources alone."""
    h = hashlib.sha256()
    for root in roots:
        root = Path(root)
        for path in sorted(root.rglob("*.py")):
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}".encode())
            h.update(path.read_bytes())
    for root in assets:
        root = Path(root)
        for path in sorted(p for p in root.rglob("*") if p.is_file()):
            if "__pycache__" in path.parts:
                continue
            h.update(f"assets:{root.name}/{path.relative_to(root).as_posix()}".encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def code_version(roots: Iterable[Path]) -> dict[str, str]:
    """The package version, the git commit (when in a git checkout) and a hash of the sources."""
    from pipeline import __version__

    roots = list(roots)
    out = {"package": __version__, "source_sha256": source_hash(roots)}
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=next(iter(roots), None),
        )
        if commit.returncode == 0:
            out["git"] = commit.stdout.strip()
    except (OSError, subprocess.SubprocessError, StopIteration):
        pass
    out["host"] = socket.gethostname()
    return out
