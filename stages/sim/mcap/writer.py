"""MCAP episode writer with standard Foxglove schemas, generic over any MuJoCo model.

One :class:`EpisodeWriter` writes one simulated episode to one MCAP file that Foxglove opens
without configuration:

- ``/tf`` (``foxglove.FrameTransforms``): world -> every published body, every frame, plus extra
  frames such as ``goal``;
- ``/scene/collision`` and ``/scene/visual`` (``foxglove.SceneUpdate``): the model's colliding and
  non-colliding geoms as frame-locked primitives on their body frames, written once with the first
  frame; ``/scene/goal``: a translucent copy of the goal body's collision geoms on frame ``goal``;
- ``/contacts`` (``foxglove.SceneUpdate``): contact points and force arrows, every frame;
- JSON channels (``jsonschema``) with numeric fields for Plot panels, one per topic;
- MCAP metadata record ``episode`` (artifact id, object, seed, outcome, ...), also as JSON messages
  on ``/episode/metadata`` for a Table panel: as known at the first frame, and final at the last.

Message times are simulation time. Files are zstd-chunked and indexed, written to ``<path>.partial``
and renamed on a clean close, so a crash never leaves a half-written log under ``path``. Each
writer owns its own ``foxglove.Context``, so writers in one process (or in worker processes) never
share channels.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from importlib import metadata as _dist
from pathlib import Path
from typing import Any

import foxglove
import mujoco
import numpy as np
from foxglove.channels import SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import FrameTransforms, SceneUpdate, Timestamp

from stages.sim.mcap import json_channels, scene
from stages.sim.mcap.contacts import ContactMarkers, contact_update, contacts_from_data
from stages.sim.mcap.tf import FrameTransformsEncoder

__all__ = [
    "COMPRESSIONS",
    "ContactMarkers",
    "EpisodeWriter",
    "McapWriterError",
    "TOPIC_CONTACTS",
    "TOPIC_SCENE_COLLISION",
    "TOPIC_METADATA",
    "TOPIC_SCENE_GOAL",
    "TOPIC_SCENE_VISUAL",
    "TOPIC_TF",
    "contacts_from_data",
]

TOPIC_TF = "/tf"
TOPIC_CONTACTS = "/contacts"
TOPIC_SCENE_COLLISION = "/scene/collision"
TOPIC_SCENE_VISUAL = "/scene/visual"
TOPIC_SCENE_GOAL = "/scene/goal"
TOPIC_METADATA = "/episode/metadata"
GOAL_FRAME = "goal"
COMPRESSIONS = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, None: None}
_RESERVED = (
    TOPIC_TF,
    TOPIC_CONTACTS,
    TOPIC_SCENE_COLLISION,
    TOPIC_SCENE_VISUAL,
    TOPIC_SCENE_GOAL,
    TOPIC_METADATA,
)


class McapWriterError(ValueError):
    """Bad argument or call order for :class:`EpisodeWriter`."""


def _timestamp(t_ns: int) -> Timestamp:
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _checked_bodies(
    model: mujoco.MjModel, bodies: Sequence[int] | None, goal_body: int | None
) -> tuple[int, ...]:
    """The published body ids (default: all but the world); raises on bad ids."""
    if bodies is None:
        bodies = range(1, model.nbody)
    bodies_t = tuple(int(b) for b in bodies)
    bad = [b for b in bodies_t if not 1 <= b < model.nbody]
    if bad or len(set(bodies_t)) != len(bodies_t):
        raise McapWriterError(
            f"bodies must be distinct ids in [1, {model.nbody - 1}] (0 is the world), got {bad}"
        )
    if goal_body is not None and not 0 < goal_body < model.nbody:
        raise McapWriterError(f"goal_body must be in [1, {model.nbody - 1}], got {goal_body}")
    return bodies_t


class EpisodeWriter:
    """Writes one simulated episode of a MuJoCo model to an MCAP file for Foxglove.

    Use as a context manager; call :meth:`write_frame` once per recorded frame with strictly
    increasing simulation time.

    Args:
        path: destination ``.mcap`` file; written as ``<path>.partial`` and renamed on close.
        model: the compiled MuJoCo model the frames come from.
        bodies: body ids to publish on ``/tf`` (default: every body except the world body);
            only their geoms (and the world body's) are drawn.
        world_frame: frame id of MuJoCo's world body.
        metadata: string key/values for the ``episode`` metadata record; extend it later with
            :meth:`update_metadata` (e.g. outcome and reason).
        geom_groups: geom groups (0..5) to draw.
        compression: chunk compression, one of "zstd", "lz4" or None.
        goal_body: a body (the object) whose collision geoms are drawn translucent on frame
            ``goal_frame``, as the goal pose.
        goal_frame: the goal's frame: a published body (e.g. a mocap goal marker, moved through
            ``data.mocap_pos``) or an extra frame given with ``frames={goal_frame: (pos, quat)}``
            from the first :meth:`write_frame` on.
        arrow_scale: force arrow length per unit of contact magnitude [m/N].
        max_mesh_faces: meshes above this face count are decimated for display.
        overwrite: replace an existing file at ``path``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        model: mujoco.MjModel,
        *,
        bodies: Sequence[int] | None = None,
        world_frame: str = "world",
        metadata: dict[str, str] | None = None,
        geom_groups: Sequence[int] = (0, 1, 2, 3),
        compression: str | None = "zstd",
        goal_body: int | None = None,
        goal_frame: str = GOAL_FRAME,
        arrow_scale: float = 0.02,
        max_mesh_faces: int = 2000,
        overwrite: bool = False,
    ) -> None:
        if not isinstance(model, mujoco.MjModel):
            raise McapWriterError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if compression not in COMPRESSIONS:
            raise McapWriterError(
                f"compression {compression!r} is not one of {sorted(map(str, COMPRESSIONS))}"
            )
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise McapWriterError(f"{self.path} exists; pass overwrite=True to replace it")
        if not world_frame:
            raise McapWriterError("world_frame must be a non-empty string")
        if not (np.isfinite(arrow_scale) and arrow_scale > 0):
            raise McapWriterError(f"arrow_scale must be > 0 [m/N], got {arrow_scale}")
        self.bodies = _checked_bodies(model, bodies, goal_body)
        self.model = model
        self.world_frame = world_frame
        self.frame_ids = scene.body_frame_ids(model, world_frame)  # index = body id
        self._geoms = scene.SceneGeometry(
            model, self.frame_ids, (0, *self.bodies), geom_groups, max_mesh_faces
        )
        published = {self.frame_ids[b] for b in self.bodies}
        if goal_frame in self.frame_ids and goal_frame not in published:
            raise McapWriterError(f"goal_frame {goal_frame!r} is a body that bodies leaves out")
        self._goal_body = goal_body
        self._goal_frame = goal_frame
        self._goal_on_body = goal_frame in published
        self._arrow_scale = float(arrow_scale)
        self._metadata: dict[str, str] = {}
        self.update_metadata(metadata or {})
        self._extra_frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._body_index = np.array(self.bodies, dtype=int)
        self._tf_encoder = self._encoder()
        self._json = json_channels.JsonChannels(reserved=_RESERVED)
        self._last_ns = -1
        self._metadata_sent: dict[str, str] = {}
        self.frames_written = 0
        self._closed = False
        self._partial = self.path.with_name(self.path.name + ".partial")
        self._partial.parent.mkdir(parents=True, exist_ok=True)
        self._open(compression)

    def _open(self, compression: str | None) -> None:
        """Opens the .partial file and the channels, in a context of this writer's own."""
        # Own context: channels of two writers in one process never mix.
        self._context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=COMPRESSIONS[compression], compression_threads=0, chunk_size=1 << 20
        )
        self._writer = foxglove.open_mcap(
            self._partial, allow_overwrite=True, context=self._context, writer_options=options
        )
        # /tf is encoded here (vectorized) and logged as bytes on a FrameTransforms channel.
        self._tf = foxglove.Channel(
            TOPIC_TF,
            schema=FrameTransforms.get_schema(),
            message_encoding="protobuf",
            context=self._context,
        )
        self._contacts = foxglove.Channel(
            TOPIC_CONTACTS,
            schema=SceneUpdate.get_schema(),
            message_encoding="protobuf",
            context=self._context,
        )
        self._static = {
            topic: SceneUpdateChannel(topic, context=self._context)
            for topic in (TOPIC_SCENE_COLLISION, TOPIC_SCENE_VISUAL, TOPIC_SCENE_GOAL)
        }

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close(discard=exc_type is not None)

    @property
    def skipped_geoms(self) -> tuple[int, ...]:
        """Geom ids of drawable groups that have no Foxglove primitive (hfield, sdf, ...)."""
        return self._geoms.skipped

    def update_metadata(self, metadata: Mapping[str, str]) -> None:
        """Adds string key/values to the ``episode`` metadata record written on close."""
        for key, value in metadata.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise McapWriterError(
                    f"metadata must map str to str, got {key!r}: {type(value).__name__}"
                )
        self._metadata.update(metadata)

    # -- per-frame output ------------------------------------------------------------------
    def write_frame(
        self,
        t: float,
        data: mujoco.MjData,
        *,
        contacts: ContactMarkers | None = None,
        numeric: Mapping[str, Mapping[str, Any]] | None = None,
        frames: Mapping[str, tuple[Sequence[float], Sequence[float]]] | None = None,
    ) -> None:
        """Writes one frame: ``/tf``, ``/contacts`` and one message per numeric channel.

        Args:
            t: simulation time of the frame [s]; strictly increasing between calls.
            data: simulation data of ``model`` (uses ``xpos``/``xquat``).
            contacts: contacts to draw; None draws none.
            numeric: topic -> {field: number or flat list of numbers}, e.g.
                ``{"/fingers/force": {"thumb": 0.3, ...}}``; fields fixed per topic.
            frames: extra frames published under the world frame from now on, name ->
                (position (3,) [m], quaternion (4,) w-x-y-z); e.g. ``{"goal": (pos, quat)}``.
        """
        t_ns = self._check_time(t, strict=True)
        if data.xpos.shape[0] != self.model.nbody:
            raise McapWriterError(
                f"data has {data.xpos.shape[0]} bodies, the writer's model {self.model.nbody}"
            )
        for name, (pos, quat) in (frames or {}).items():
            known = name in self._extra_frames
            self._extra_frames[name] = self._checked_pose(name, pos, quat)
            if not known:
                self._tf_encoder = self._encoder()
        if self.frames_written == 0:
            self._write_static(t_ns, _timestamp(t_ns))
            self._write_metadata_message(t_ns)
        self._tf.base.log(self._transforms(data, t_ns), t_ns)
        # The frame's time is taken once its /tf is out, even if a later part raises.
        self._last_ns = t_ns
        self.frames_written += 1
        update = contact_update(contacts, self.world_frame, t_ns, self._arrow_scale)
        self._contacts.base.log(update, t_ns)
        for topic, payload in (numeric or {}).items():
            self._json.write(self._context, topic, t_ns, payload, numbers_only=True)

    def write_json(self, topic: str, t: float, payload: Mapping[str, Any]) -> None:
        """Writes one JSON message (numbers, booleans, strings, number lists, nested objects).

        Args:
            topic: channel topic, e.g. "/episode/events"; its fields are fixed by the first call.
            t: simulation time [s]; non-decreasing per topic.
            payload: the message.
        """
        self._json.write(self._context, topic, self._check_time(t, strict=False), payload)

    def close(self, *, discard: bool = False) -> None:
        """Finishes the file (metadata, summary, index) and renames it to ``path``.

        Args:
            discard: delete the partial file instead (used when the episode raised).
        """
        if self._closed:
            return
        self._closed = True
        if not discard:
            if self._metadata != self._metadata_sent and self.frames_written:
                self._write_metadata_message(self._last_ns)
            self._writer.write_metadata("episode", dict(self._metadata))
            self._writer.write_metadata("dexforge.writer", self._writer_info())
        self._writer.close()
        self._json.release()
        json_channels.release_channel(self._tf)
        json_channels.release_channel(self._contacts)
        if discard:
            self._partial.unlink(missing_ok=True)
        else:
            os.replace(self._partial, self.path)

    # -- helpers ---------------------------------------------------------------------------
    def _check_time(self, t: float, *, strict: bool) -> int:
        if self._closed:
            raise McapWriterError(f"writer for {self.path} is closed")
        if not np.isfinite(t) or t < 0:
            raise McapWriterError(f"time must be finite and >= 0 [s], got {t}")
        t_ns = round(float(t) * 1e9)
        if strict and t_ns <= self._last_ns:
            raise McapWriterError(
                f"frame time {t} s must be greater than the previous frame's "
                f"{self._last_ns * 1e-9} s"
            )
        return t_ns

    def _write_metadata_message(self, t_ns: int) -> None:
        """The metadata as a JSON message for a Table panel (at the first and the last frame)."""
        if self._metadata:
            self._json.write_strings(self._context, TOPIC_METADATA, t_ns, self._metadata)
            self._metadata_sent = dict(self._metadata)

    def _checked_pose(self, name: str, pos: Any, quat: Any) -> tuple[np.ndarray, np.ndarray]:
        p, q = np.asarray(pos, dtype=float), np.asarray(quat, dtype=float)
        if name in self.frame_ids or name == self.world_frame or not name:
            raise McapWriterError(f"extra frame {name!r} clashes with a body frame or is empty")
        if (
            p.shape != (3,)
            or q.shape != (4,)
            or not (np.isfinite(p).all() and np.isfinite(q).all())
        ):
            raise McapWriterError(f"frame {name!r} needs finite pos (3,) and quat (4,) w-x-y-z")
        norm = float(np.linalg.norm(q))
        if norm < 1e-9:
            raise McapWriterError(f"frame {name!r} quaternion has zero norm")
        return p, q / norm

    def _encoder(self) -> FrameTransformsEncoder:
        children = [self.frame_ids[b] for b in self.bodies] + list(self._extra_frames)
        return FrameTransformsEncoder(self.world_frame, children)

    def _transforms(self, data: mujoco.MjData, t_ns: int) -> bytes:
        pos, quat = data.xpos[self._body_index], data.xquat[self._body_index]
        if self._extra_frames:
            extra = list(self._extra_frames.values())
            pos = np.vstack([pos, *(p for p, _ in extra)])
            quat = np.vstack([quat, *(q for _, q in extra)])
        return self._tf_encoder.encode(t_ns, pos, quat)

    def _write_static(self, t_ns: int, stamp: Timestamp) -> None:
        goal_frame = self._goal_frame
        if self._goal_body is not None and not (
            self._goal_on_body or goal_frame in self._extra_frames
        ):
            raise McapWriterError(
                f"goal_body is set: pass frames={{{goal_frame!r}: (pos, quat)}} with the first "
                "frame, or name a published body as goal_frame"
            )
        collision, visual = self._geoms.entities(stamp)
        goal = self._geoms.goal_entity(self._goal_body, goal_frame, stamp)
        for topic, entities in (
            (TOPIC_SCENE_COLLISION, collision),
            (TOPIC_SCENE_VISUAL, visual),
            (TOPIC_SCENE_GOAL, [goal] if goal is not None else []),
        ):
            self._static[topic].log(SceneUpdate(entities=entities), log_time=t_ns)

    def _writer_info(self) -> dict[str, str]:
        m = self.model
        return {
            "nbody": str(m.nbody),
            "ngeom": str(m.ngeom),
            "timestep": repr(float(m.opt.timestep)),
            "frames": str(self.frames_written),
            "world_frame": self.world_frame,
            "mujoco": mujoco.__version__,
            "foxglove_sdk": _dist.version("foxglove-sdk"),
        }
