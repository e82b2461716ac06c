"""What other stages read of the synthesize stage (its public reader).

The synthesize artifact is a LeRobot-v3-like dataset (read it with
:class:`stages.datasets.EpisodeDataset`); its params are a :class:`SynthesizeConfig`
(``upstream["synthesize"].config``). Which push-mode
contact configurations it pushes is :func:`push_configs` (``configs_per_object`` of them per
object; ``SynthesizeConfig(configs_per_object=0)``: every one), which train's demonstrations
and the evaluation's scripted reference use too. Other stages import nothing else of
``stages.synthesize``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping

import numpy as np

from stages.contacts.reader import read_contacts, to_numpy
from stages.relocation.contact import ContactConfig
from stages.synthesize.config import SynthesizeConfig

__all__ = ["SynthesizeConfig", "push_configs"]


def push_configs(upstream: Mapping, cfg: SynthesizeConfig) -> list[ContactConfig]:
    """Push-mode configurations of the contacts artifact, ``configs_per_object`` per object."""
    table = read_contacts(upstream["contacts"].shard_dirs)
    cols = {name: table.column(name).to_pylist() for name in ("config_id", "object_id", "mode")}
    hand_q = to_numpy(table, "hand_q")
    pose = to_numpy(table, "object_pose")
    contact = to_numpy(table, "in_contact").astype(bool)
    normal = to_numpy(table, "contact_normal_obj")
    order = np.argsort(np.asarray(cols["config_id"]), kind="stable")
    taken: Counter = Counter()
    out = []
    for i in order:
        if cols["mode"][i] != "push" or not contact[i].any():
            continue
        obj = cols["object_id"][i]
        if cfg.configs_per_object and taken[obj] >= cfg.configs_per_object:
            continue
        taken[obj] += 1
        out.append(
            ContactConfig(
                int(cols["config_id"][i]),
                obj,
                hand_q[i],
                pose[i],
                contact[i],
                normal[i].reshape(-1, 3),
            )
        )
    return out
