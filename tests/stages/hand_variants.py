"""Hand specs the tests build from dexforge_right (not a test module): the thumb listed first,
and a four-fingered hand without the little finger (its MJCF pruned with MjSpec)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import yaml

from stages.sim.hand_spec import HAND_ROOT

__all__ = ["four_finger_hand", "thumb_first_hand"]

_BASE = HAND_ROOT / "dexforge_right"


def _raw() -> dict:
    raw = yaml.safe_load((_BASE / "hand.yaml").read_text())
    raw["mjcf"] = str(_BASE / raw["mjcf"])
    return raw


def thumb_first_hand(folder: Path) -> Path:
    """dexforge_right's hand.yaml with the thumb listed first (th, ff, mf, rf, lf)."""
    raw = _raw()
    raw["name"] = "thumb_first"
    raw["fingers"] = raw["fingers"][4:] + raw["fingers"][:4]
    path = folder / "thumb_first.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def four_finger_hand(folder: Path) -> Path:
    """dexforge_right without its little finger: the MJCF with the ``lfmetacarpal`` subtree,
    its actuators and excludes deleted (MjSpec), and a hand.yaml of four fingers."""
    spec = mujoco.MjSpec.from_file(str(_BASE / "dexforge_right.xml"))
    lf_bodies = {"lfmetacarpal", "lfknuckle", "lfproximal", "lfmiddle", "lfdistal"}
    for act in list(spec.actuators):
        if act.name.startswith("A_LF"):
            spec.delete(act)
    for exclude in list(spec.excludes):
        if exclude.bodyname1 in lf_bodies or exclude.bodyname2 in lf_bodies:
            spec.delete(exclude)
    spec.delete(spec.body("lfmetacarpal"))
    xml = folder / "four_finger.xml"
    xml.write_text(spec.to_xml())
    raw = _raw()
    raw["name"] = "four_finger"
    raw["mjcf"] = str(xml)
    raw["fingers"] = [f for f in raw["fingers"] if f["name"] != "lf"]
    raw["poses"] = {
        k: {j: v for j, v in p.items() if not j.startswith("LF")} for k, p in raw["poses"].items()
    }
    path = folder / "four_finger.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path
