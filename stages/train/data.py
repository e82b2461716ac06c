"""Training arrays of the three networks, built from the synthesize and contacts artifacts.

Sequence models see windows of ``H + Tf`` consecutive frames of one episode: the window of
position i holds frames ``i-H+1 .. i+Tf``. Indices outside the episode are clamped to its first
or last frame (the hand waits before the push and holds after it), so a window never mixes two
episodes. Positions run over ``0 .. T-2`` (at least one real future frame).

The contact-building policy learns, per push configuration, the initial hand configuration
(contacts' ``hand_q``) from the object point cloud and the push's goal relative to the start
pose (see :func:`contact_arrays` for where the goals of configurations that were never
synthesized come from). Clouds are hull vertices placed at the object's rest pose, in the
*table frame* (origin at the table-top centre, world axes), the frame in which the wrist
coordinates live. The planar frames and scene turns of the samples are
:mod:`~stages.relocation.geometry`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
import pyarrow as pa

from stages.contacts.reader import read_contacts, to_numpy
from stages.datasets import EpisodeDataset
from stages.relocation.geometry import goal_offset, rotate_sample, rotate_windows
from stages.sim.surface import object_points
from stages.train.clouds import CloudSource

__all__ = [
    "SEQ_FEATURES",
    "ContactArrays",
    "ContactSampling",
    "DataError",
    "SequenceArrays",
    "contact_arrays",
    "dexmove_arrays",
    "load_sequences",
    "push_goal",
    "tafonet_arrays",
    "window_indices",
    "with_rotations",
]

SEQ_FEATURES = (
    "observation.finger_joints",
    "observation.wrist",
    "observation.object_pose_planar",
    "observation.goal_pose",
    "observation.contact",
    "observation.force",
    "observation.tactile",
)


class DataError(ValueError):
    """Training data that is missing or unusable (the message says which and why)."""


class SequenceArrays(NamedTuple):
    """Frames of the training episodes and the windows over them."""

    frames: dict[str, np.ndarray]  # feature -> (N_frames, ...)
    windows: np.ndarray  # (N_windows, H + Tf) flat frame indices
    episode: np.ndarray  # (N_windows,) storage index of each window's episode


class ContactArrays(NamedTuple):
    """Samples of the contact-building policy (``rotations`` per push configuration)."""

    points: np.ndarray  # (N, P, 3) object clouds, table frame [m]
    goal: np.ndarray  # (N, 3) goal relative to the start pose (x, y [m], yaw [rad])
    hand: np.ndarray  # (N, 28) initial wrist pose + finger joints
    config_id: np.ndarray  # (N,)
    synthesized: np.ndarray  # (N,) bool: goal from a synthesized push (else afforded)


def window_indices(lengths: Sequence[int], history: int, future: int) -> tuple[np.ndarray, ...]:
    """Flat frame indices of every ``history + future`` window inside each episode.

    Args:
        lengths: frames per episode, in storage order.
        history: H, frames up to and including the current one.
        future: Tf, frames after it.

    Returns:
        (windows (N, H + Tf) int64, episode (N,) int64).
    """
    if history < 1 or future < 1:
        raise DataError(f"history and future must be >= 1, got {history}, {future}")
    offsets = np.arange(-history + 1, future + 1)  # (H + Tf,)
    out, ep = [], []
    start = 0
    for e, t in enumerate(int(n) for n in lengths):
        if t >= 2:
            pos = np.arange(t - 1)[:, None] + offsets[None]  # (T - 1, H + Tf)
            out.append(start + np.clip(pos, 0, t - 1))
            ep.append(np.full(t - 1, e))
        start += t
    if not out:
        return np.zeros((0, history + future), np.int64), np.zeros(0, np.int64)
    return np.concatenate(out).astype(np.int64), np.concatenate(ep).astype(np.int64)


def load_sequences(
    shard_dirs: Sequence[Path], heldout: Sequence[str], history: int, future: int
) -> SequenceArrays:
    """Windows over the synthesized episodes of every object not in ``heldout``."""
    ds = EpisodeDataset(shard_dirs)
    meta = ds.episodes()
    if ds.num_episodes == 0:
        raise DataError(f"the synthesize artifact {list(map(str, shard_dirs))} has no episodes")
    keep = ~np.isin(meta["object_id"].astype(str), list(heldout))
    if not keep.any():
        objects = sorted(set(meta["object_id"].astype(str)))
        raise DataError(
            f"no synthesized episodes left for training: held-out objects {list(heldout)} "
            f"cover every object of the artifact {objects}"
        )
    lengths = meta["length"].astype(int)
    rows = np.concatenate(
        [
            np.arange(s, s + n)
            for s, n, k in zip(np.cumsum(lengths) - lengths, lengths, keep, strict=True)
            if k
        ]
    )
    frames = {name: np.asarray(ds.frames(name)[rows]) for name in SEQ_FEATURES}
    windows, episode = window_indices(lengths[keep], history, future)
    if len(windows) == 0:
        raise DataError("the training episodes are all shorter than 2 frames")
    return SequenceArrays(frames, windows, np.flatnonzero(keep)[episode])


def tafonet_arrays(seq: SequenceArrays, history: int) -> dict[str, np.ndarray]:
    """TaFo-Net batch arrays (``TaFoNet.batch_spec`` keys) of every window."""
    f, w = seq.frames, seq.windows
    return {
        "tactile": f["observation.tactile"][w],
        "forces": f["observation.force"][w],
        "object_pose": f["observation.object_pose_planar"][w[:, :history]],
        "goal": f["observation.goal_pose"][w[:, 0]],
    }


def dexmove_arrays(seq: SequenceArrays, history: int) -> dict[str, np.ndarray]:
    """DexMove-Policy batch arrays (``DexMovePolicy.batch_spec`` keys) of every window.

    The desired forces of training are the recorded future forces (TaFo-Net's targets).
    """
    f, w = seq.frames, seq.windows
    hist, fut = w[:, :history], w[:, history:]
    return {
        "joints": f["observation.finger_joints"][hist],
        "wrist": f["observation.wrist"][hist],
        "object_pose": f["observation.object_pose_planar"][hist],
        "contacts": f["observation.contact"][hist].astype(np.float32),
        "forces": f["observation.force"][hist],
        "goal": f["observation.goal_pose"][w[:, 0]],
        "desired_forces": f["observation.force"][fut],
        "future_joints": f["observation.finger_joints"][fut],
        "future_wrist": f["observation.wrist"][fut],
    }


def push_goal(
    object_pose: np.ndarray, in_contact: np.ndarray, normal_obj: np.ndarray, distance: float
) -> np.ndarray | None:
    """The planar goal of the push a configuration affords (x, y [m], yaw [rad]).  # (3,)

    The object moves ``distance`` along the contacting pads' mean inward normal, projected on
    the table (the centre direction the synthesize stage draws its pushes around), at the
    same yaw.

    Args:
        object_pose: object pose, world (x, y, z [m], qw, qx, qy, qz).  # (7,)
        in_contact: pads in contact.  # (F,) bool
        normal_obj: outward contact normals, object frame.  # (F, 3)
        distance: push distance [m].

    Returns:
        The goal, or None when no pad touches or the inward normals cancel on the table.
    """
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(object_pose[3:], dtype=np.float64))
    normals = np.asarray(normal_obj, dtype=np.float64)[np.asarray(in_contact, bool)]
    inward = -(normals @ rot.reshape(3, 3).T)[:, :2].sum(axis=0)  # (2,)
    norm = float(np.linalg.norm(inward))
    if norm < 1e-9:
        return None
    w, x, y, z = np.asarray(object_pose[3:], dtype=np.float64)
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    xy = np.asarray(object_pose[:2], dtype=np.float64) + distance * inward / norm
    return np.array([xy[0], xy[1], yaw])


@dataclass(frozen=True)
class ContactSampling:
    """How :func:`contact_arrays` turns configurations into samples.

    Attributes:
        n_points: points per cloud.
        table_height: height of the table top [m].
        rotations: turned copies per configuration (1: the data as recorded).
        hand_pos: world position of the wrist origin at zero wrist action [m] (needed when
            ``rotations`` > 1).  # (3,)
        all_push_configs: also use the push configurations that were not synthesized.
        push_distance: object travel of their afforded pushes [m] (the synthesize distance).
        clouds: the samples' clouds (a fresh observed one per sample and turned copy,
            :class:`~stages.train.clouds.CloudSource`); None: each object's hull cloud.
    """

    n_points: int
    table_height: float
    rotations: int = 1
    hand_pos: np.ndarray | None = None
    all_push_configs: bool = False
    push_distance: float = 0.10
    clouds: CloudSource | None = None

    def __post_init__(self) -> None:
        if self.rotations < 1:
            raise DataError(f"rotations must be >= 1, got {self.rotations}")
        if self.rotations > 1 and self.hand_pos is None:
            raise DataError("rotations > 1 needs hand_pos, the wrist origin at zero action")
        if self.push_distance <= 0:
            raise DataError(f"push_distance must be > 0 [m], got {self.push_distance}")


# (contacts row, object id, goal offset, synthesized) of one configuration
_Sample = tuple[int, str, np.ndarray, bool]


def contact_arrays(
    synth_dirs: Sequence[Path],
    contacts_dirs: Sequence[Path],
    objects: Mapping[str, Path],
    heldout: Sequence[str],
    sampling: ContactSampling,
) -> ContactArrays:
    """Contact-policy samples of the push configurations not on a held-out object.

    The samples come from every synthesized push configuration and, with
    ``sampling.all_push_configs``, from every other push-mode configuration of the contacts
    artifact too. Their goals (:func:`goal_offset`, table-frame axes) are:

    - synthesized configurations: the synthesized episode's goal (its final object pose)
      relative to the episode's first frame, as recorded;
    - the others (never pushed, or whose pushes were all rejected): the push the
      configuration affords, :func:`push_goal` -- the object pose moved ``push_distance``
      along the contacting pads' mean inward normal (on the table plane), same yaw --
      relative to the configuration's object pose. Configurations without a usable inward
      normal are skipped.

    Clouds are :func:`object_points` at the object's contacts pose (the first configuration
    of each object met), the same for both kinds. Each configuration gives ``rotations``
    samples: the scene turned about the object's vertical axis by ``2 pi k / rotations``
    (:func:`rotate_sample`), so the pushes of the data cover every goal direction.

    Args:
        synth_dirs: synthesize shard directories.
        contacts_dirs: contacts shard directories.
        objects: object id -> decompose object directory (with object.xml).
        heldout: object ids to leave out.
        sampling: clouds, turned copies and which configurations (:class:`ContactSampling`).
    """
    episodes = EpisodeDataset(synth_dirs)
    table = read_contacts(contacts_dirs)
    samples = _synthesized_samples(episodes, table, heldout)
    if sampling.all_push_configs:
        seen = {int(to_numpy(table, "config_id")[row]) for row, *_ in samples}
        samples += _afforded_samples(table, heldout, seen, sampling.push_distance)
    return _stack_samples(samples, table, objects, heldout, sampling)


def _synthesized_samples(
    ds: EpisodeDataset, table: pa.Table, heldout: Sequence[str]
) -> list[_Sample]:
    """One sample per synthesized configuration (its first episode's recorded goal)."""
    meta = ds.episodes()
    planar = ds.frames("observation.object_pose_planar")
    goal = ds.frames("observation.goal_pose")
    starts = np.r_[0, np.cumsum(meta["length"])[:-1]].astype(int)
    row_of = {int(c): i for i, c in enumerate(to_numpy(table, "config_id"))}
    samples: list[_Sample] = []
    seen: set[int] = set()
    for e, (obj, config) in enumerate(zip(meta["object_id"], meta["config_id"], strict=True)):
        obj, config = str(obj), int(config)
        if obj in heldout or config in seen:
            continue
        if config not in row_of:
            raise DataError(f"synthesized episode {e} names config_id {config}, not in contacts")
        seen.add(config)
        g = goal_offset(planar[starts[e]], goal[starts[e]])[0]
        samples.append((row_of[config], obj, g, True))
    return samples


def _afforded_samples(
    table: pa.Table, heldout: Sequence[str], seen: set[int], distance: float
) -> list[_Sample]:
    """One sample per other push configuration: the push it affords (:func:`push_goal`)."""
    cid, pose = to_numpy(table, "config_id"), to_numpy(table, "object_pose")
    modes, owner = to_numpy(table, "mode"), to_numpy(table, "object_id")
    contact = to_numpy(table, "in_contact")
    normal = to_numpy(table, "contact_normal_obj")
    samples: list[_Sample] = []
    for row, (config, mode, obj) in enumerate(zip(cid, modes, owner, strict=True)):
        if str(mode) != "push" or str(obj) in heldout or int(config) in seen:
            continue
        target = push_goal(pose[row], contact[row], normal[row], distance)
        if target is None:
            continue
        start = np.append(pose[row][:2], target[2])  # same yaw as the goal
        samples.append((row, str(obj), goal_offset(start, target)[0], False))
    return samples


def _stack_samples(
    samples: list[_Sample],
    table: pa.Table,
    objects: Mapping[str, Path],
    heldout: Sequence[str],
    sampling: ContactSampling,
) -> ContactArrays:
    """The samples' clouds, goals and hand configurations, with their turned copies."""
    cid = to_numpy(table, "config_id")
    hand_q, pose = to_numpy(table, "hand_q"), to_numpy(table, "object_pose")
    rotations = sampling.rotations
    clouds: dict[str, np.ndarray] = {}
    pts, goals, hands, ids, synth = [], [], [], [], []
    for row, obj, g, synthesized in samples:
        if obj not in clouds:
            if obj not in objects:
                raise DataError(f"object {obj!r} is not in the decompose artifact")
            clouds[obj] = object_points(
                objects[obj] / "object.xml", sampling.n_points, pose[row], sampling.table_height
            )
        for k in range(rotations):
            cloud = clouds[obj] if sampling.clouds is None else sampling.clouds(obj, pose[row])
            if k == 0:
                p, gk, h = cloud, g.astype(np.float32), hand_q[row].astype(np.float32)
            else:
                p, gk, h = rotate_sample(
                    cloud,
                    g,
                    hand_q[row],
                    2 * np.pi * k / rotations,
                    pose[row][:2],
                    sampling.hand_pos,
                )
            pts.append(p)
            goals.append(gk)
            hands.append(h)
            ids.append(int(cid[row]))
            synth.append(synthesized)
    if not pts:
        raise DataError(f"no push configurations left for training outside {list(heldout)}")
    return ContactArrays(
        np.stack(pts),
        np.stack(goals).astype(np.float32),
        np.stack(hands).astype(np.float32),
        np.asarray(ids),
        np.asarray(synth, dtype=bool),
    )


def with_rotations(arrays: dict[str, np.ndarray], rotations: int, hand_pos: np.ndarray):
    """DexMove-Policy ``arrays`` with ``rotations - 1`` turned copies appended: the scene turned
    about the vertical through the wrist origin ``hand_pos`` by 2 pi k / rotations
    (:func:`~stages.relocation.geometry.rotate_windows`)."""
    turned = [
        rotate_windows(arrays, 2 * np.pi * k / rotations, hand_pos) for k in range(1, rotations)
    ]
    return {key: np.concatenate([arrays[key], *(t[key] for t in turned)]) for key in arrays}
