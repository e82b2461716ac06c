"""Where the Menagerie Shadow Hand lives for the tests that use it (they skip when it is absent).

``$DEXFORGE_SHARED/hands/menagerie_shadow_hand`` when ``DEXFORGE_SHARED`` is set, else
``../shared/hands/menagerie_shadow_hand`` beside the repository (the project's shared folder).
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import pytest

REPO = Path(__file__).resolve().parents[2]

__all__ = ["shadow_hand_dir", "shadow_hand_model"]


def shadow_hand_dir() -> Path | None:
    """The folder of the Menagerie Shadow Hand, or None when it is not there."""
    shared = os.environ.get("DEXFORGE_SHARED")
    root = Path(shared) if shared else REPO.parent / "shared"
    folder = root / "hands" / "menagerie_shadow_hand"
    return folder if (folder / "right_hand.xml").is_file() else None


def shadow_hand_model() -> mujoco.MjModel:
    """The compiled right Shadow Hand (its forearm fixed in the world); skips when absent."""
    folder = shadow_hand_dir()
    if folder is None:
        pytest.skip("Menagerie Shadow Hand not found (../shared/hands/menagerie_shadow_hand)")
    return mujoco.MjModel.from_xml_path(str(folder / "right_hand.xml"))
