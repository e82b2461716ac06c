"""Real grasp-mode configurations of the held-out can, built once per test session.

Shared by the relocation and train tests (not a test module): decompose + contacts (grasp mode
only, 16 samples: a thumb + index pinch and a thumb + index + ring one) of ``can_large``.
"""

from pathlib import Path

from tests.settings import fast
from tests.stages.train.upstream import run

SECS = fast(
    {
        "decompose": {"objects": ["can_large"]},
        "contacts": {"push_samples": 0, "grasp_samples": 16, "modes": ["grasp"]},
    }
)
_BUILT: dict[str, Path] = {}


def pinch_artifacts(tmp_path_factory) -> Path:
    """The artifact root (decompose, contacts) of the can's grasps; built on first use."""
    if "root" not in _BUILT:
        data = tmp_path_factory.mktemp("pinch_data")
        run("decompose", data, SECS)
        run("contacts", data, SECS)
        _BUILT["root"] = data
    return _BUILT["root"]
