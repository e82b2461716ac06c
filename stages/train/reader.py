"""What other stages read with the train stage (its public reader).

The train artifact is one shard per model, ``models/<name>/{config.json, model.pt}``:
:func:`model_dirs` finds them, :func:`stages.policies.checkpoint.load_model` loads one.
:func:`object_split` applies the three-way object split (``decompose.split``) to the decompose
artifact's objects; :func:`held_out` is what no model trains on;
:func:`stream_rng` / :func:`stream_seed` the named seed streams (:mod:`stages.train.streams`)
that keep evaluation goals apart from every training stream.
Evaluation also needs the configurations train's pinches were made from: :func:`grasp_configs`, the
grasp-mode rows of the contacts artifact that train's demonstrations and scripted expert
carry objects with (and evaluate's scripted reference), whose thumb is the hand spec's
(:func:`contacts_thumb`: the artifact's own hand's, when the caller gives none). Other
stages import nothing else of ``stages.train``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from stages.contacts.reader import ContactsTableError, read_contacts, read_meta, to_numpy
from stages.decompose.reader import SplitSection, base_ids, held_out_ids
from stages.relocation.contact import ContactConfig
from stages.sim.hand_spec import HandSpec, load_hand_spec
from stages.train.clouds import CloudError, observed_cloud
from stages.train.streams import stream_rng, stream_seed

__all__ = [
    "CloudError",
    "observed_cloud",
    "ObjectSplit",
    "SplitError",
    "contacts_thumb",
    "grasp_configs",
    "held_out",
    "model_dirs",
    "object_split",
    "stream_rng",
    "stream_seed",
    "with_variants",
]

PARTS = ("train", "validation", "test")


class SplitError(ValueError):
    """An object split that overlaps; the message names the object and both parts."""


class ObjectSplit(NamedTuple):
    """The objects of a decompose artifact in the three parts (index order; scaled copies in
    their base object's part)."""

    train: tuple[str, ...]
    validation: tuple[str, ...]
    test: tuple[str, ...]

    def part_of(self, object_id: str) -> str:
        """``train``, ``validation`` or ``test``; KeyError for an object not in the artifact."""
        for name in PARTS:
            if object_id in getattr(self, name):
                return name
        raise KeyError(object_id)


def object_split(split: SplitSection, decompose_dirs: Sequence[Path]) -> ObjectSplit:
    """The split ``split`` (``decompose.split``) applied to the decompose artifact's objects: a
    scaled copy goes where its base object goes.

    Raises:
        SplitError: an object listed in one part whose scaled-copy base is in another (e.g.
            ``can_large`` in validation and ``can_large_x125`` in test).
    """
    listed = {o: "validation" for o in split.validation} | {o: "test" for o in split.test}
    parts: dict[str, list[str]] = {p: [] for p in PARTS}
    for object_id, base in base_ids(decompose_dirs).items():
        own, inherited = listed.get(object_id), listed.get(base)
        if own and inherited and own != inherited:
            raise SplitError(
                f"decompose.split: {object_id} is in {own} but its base object {base} is in "
                f"{inherited}; a scaled copy belongs to its base object's part"
            )
        parts[own or inherited or "train"].append(object_id)
    return ObjectSplit(*(tuple(parts[p]) for p in PARTS))


def held_out(upstream: Mapping[str, Any]) -> tuple[str, ...]:
    """The objects no model trains on: the upstream decompose artifact's split
    (``decompose.split``) validation and test objects, then any scaled copy of one."""
    view = upstream["decompose"]
    return held_out_ids(view.config.split.held_out, view.shard_dirs)


def with_variants(split: SplitSection, decompose_dirs: Sequence[Path]) -> SplitSection:
    """``split`` with every scaled copy of a validation or test object added to its part
    (what training must leave out); the listed objects first, in their order."""
    parts = object_split(split, decompose_dirs)

    def grown(listed: tuple[str, ...], found: tuple[str, ...]) -> tuple[str, ...]:
        return (*listed, *(o for o in found if o not in listed))

    return dataclasses.replace(
        split,
        validation=grown(split.validation, parts.validation),
        test=grown(split.test, parts.test),
    )


def grasp_configs(contacts_dirs: Sequence[Path], thumb: int | None = None) -> list[ContactConfig]:
    """Grasp-mode configurations of the contacts artifact with the thumb and at least one
    finger touching (a pinch), in config-id order.

    Args:
        contacts_dirs: the contacts artifact's shard directories.
        thumb: the thumb's pad index (the hand spec's ``thumb_index``: any finger); None: that
            of the hand the artifact was made with (:func:`contacts_thumb`).
    """
    if thumb is None:
        thumb = contacts_thumb(contacts_dirs)
    table = read_contacts(list(contacts_dirs))
    cols = {k: table.column(k).to_pylist() for k in ("config_id", "object_id", "mode")}
    hand_q, pose = to_numpy(table, "hand_q"), to_numpy(table, "object_pose")
    contact = to_numpy(table, "in_contact").astype(bool)
    normal = to_numpy(table, "contact_normal_obj")
    out = []
    for i in np.argsort(np.asarray(cols["config_id"]), kind="stable"):
        if cols["mode"][i] != "grasp" or not (
            contact[i][thumb] and np.delete(contact[i], thumb).any()
        ):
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


def contacts_thumb(contacts_dirs: Sequence[Path]) -> int:
    """The thumb's pad index of the hand a contacts artifact was made with: the hand its meta
    names (``scene.hand``, loaded as the contacts stage loaded it), checked against the
    meta's finger order.

    Raises:
        ContactsTableError: no shard, or the hand's fingers are not the artifact's.
    """
    if not contacts_dirs:
        raise ContactsTableError("no contacts shards given")
    meta = read_meta(Path(contacts_dirs[0]))
    spec = _hand(str(meta["scene"]["hand"]))
    if list(spec.finger_names) != list(meta["fingers"]):
        raise ContactsTableError(
            f"contacts artifact {str(contacts_dirs[0])!r}: hand {meta['scene']['hand']!r} has "
            f"fingers {list(spec.finger_names)}, the artifact {meta['fingers']}; pass thumb="
        )
    return spec.thumb_index


@functools.lru_cache(maxsize=4)
def _hand(name: str) -> HandSpec:
    return load_hand_spec(name)


def model_dirs(train_shards: Sequence[Path]) -> dict[str, Path]:
    """Model name -> checkpoint directory over the train artifact's shards."""
    out = {}
    for d in train_shards:
        for cfg in sorted((Path(d) / "models").glob("*/config.json")):
            out[cfg.parent.name] = cfg.parent
    return out
