"""What other stages read with the train stage (its public reader).

The train artifact is one shard per model, ``models/<name>/{config.json, model.pt}``:
:func:`model_dirs` finds them, :func:`stages.policies.checkpoint.load_model` loads one.
Evaluation also needs the configurations train's pinches were made from: :func:`grasp_configs`, the
grasp-mode rows of the contacts artifact that train's demonstrations and scripted expert
carry objects with (and evaluate's scripted reference). Other stages import nothing else of
``stages.train``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stages.contacts.reader import read_contacts, to_numpy
from stages.relocation.contact import ContactConfig

__all__ = ["grasp_configs", "model_dirs"]


def grasp_configs(contacts_dirs: Sequence[Path]) -> list[ContactConfig]:
    """Grasp-mode configurations of the contacts artifact with the thumb (the last pad) and at
    least one finger touching (a pinch), in config-id order."""
    table = read_contacts(list(contacts_dirs))
    cols = {k: table.column(k).to_pylist() for k in ("config_id", "object_id", "mode")}
    hand_q, pose = to_numpy(table, "hand_q"), to_numpy(table, "object_pose")
    contact = to_numpy(table, "in_contact").astype(bool)
    normal = to_numpy(table, "contact_normal_obj")
    out = []
    for i in np.argsort(np.asarray(cols["config_id"]), kind="stable"):
        if cols["mode"][i] != "grasp" or not (contact[i][-1] and contact[i][:-1].any()):
            continue
        out.append(
            ContactConfig(
                int(cols["config_id"][i]),
                cols["object_id"][i],
                hand_q[i],
                pose[i],
                contact[i],
                normal[i].reshape(-1, 3),
            )
        )
    return out


def model_dirs(train_shards: Sequence[Path]) -> dict[str, Path]:
    """Model name -> checkpoint directory over the train artifact's shards."""
    out = {}
    for d in train_shards:
        for cfg in sorted((Path(d) / "models").glob("*/config.json")):
            out[cfg.parent.name] = cfg.parent
    return out
