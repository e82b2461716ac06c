"""Held-state storage: MuJoCo state vectors with the fingerprint of the model they belong to.

A state is ``mj_getState(model, data, STATE_SPEC)``. ``STATE_SPEC`` is
``mjSTATE_INTEGRATION``: the full physics state (``mjSTATE_FULLPHYSICS``: time, qpos, qvel,
act, history, plugin and plastic state) plus the user inputs (ctrl, applied forces, mocap,
equality flags) and the solver warm start. The user inputs are what the controller was doing,
and the warm start is the previous step's acceleration that the solver starts from, so without
them a restored rollout is only close to, not bit-identical with, the original one.

The fingerprint of a model is a hash of the compiled model's content (:func:`model_parts`):
every array, size and option of the ``MjModel`` (mesh vertices and faces included) except the
file paths it was compiled from (``paths``, ``npaths``, ``*_pathadr``, ``nbuffer``), so it is
the same wherever the decompose artifact and the hand assets lie (a copied or moved ``data/``
keeps its states valid). Two builds of the same scene give the same fingerprint; a state
restored into any other model is refused with :class:`FingerprintMismatch`, and the release
stage's refusal names the parts of the model that differ.

A library file (``held_states/<skill>.npz``) holds per state: the state vector, the reference
action (the grasp the fingers hold), finger joint angles, object pose, per-finger contact flags
and forces, the disturbance-test results, and the model fingerprint.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from pipeline.errors import InputError

__all__ = [
    "ARRAY_FIELDS",
    "STATE_SPEC",
    "FingerprintMismatch",
    "HeldStateLibrary",
    "LibraryError",
    "capture_state",
    "fingerprint_of_parts",
    "library_from_states",
    "load_library",
    "model_fingerprint",
    "model_parts",
    "mismatch_message",
    "parts_differing",
    "restore_state",
    "save_library",
]

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""The state signature stored (full physics + user inputs + warm start)."""

ARRAY_FIELDS = (
    "state",
    "reference",
    "finger_q",
    "object_pose",
    "in_contact",
    "finger_force",
    "translation",
    "rotation",
    "config_id",
)
"""The per-state arrays of a library, in :class:`HeldStateLibrary` order."""


class LibraryError(InputError):
    """A missing, empty or malformed held-state library (a one-line error for the CLI)."""


class FingerprintMismatch(LibraryError):
    """A state was restored into a model other than the one it was captured in."""


_PATH_FIELDS = ("paths", "npaths", "nbuffer")
"""``MjModel`` fields that hold where files were read from, not what the model is (``nbuffer``:
the size of the model's memory block, which holds the paths too)."""

_STRUCTS = ("opt", "vis", "stat")
"""``MjModel`` fields that are option structs (hashed field by field)."""


def _feed(h, name: str, value) -> None:
    """Add one named value (array, number, bytes or nested struct) to a hash."""
    h.update(name.encode() + b"\0")
    if isinstance(value, np.ndarray):
        h.update(f"{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, bytes | str):
        h.update(value.encode() if isinstance(value, str) else value)
    elif isinstance(value, bool | int | float):
        h.update(repr(value).encode())
    else:  # a struct (MjOption, MjVisual and its members, MjStatistic)
        for attr in _public_fields(value):
            _feed(h, f"{name}.{attr}", getattr(value, attr))


def _public_fields(obj) -> list[str]:
    return [a for a in sorted(dir(obj)) if not a.startswith("_") and not callable(getattr(obj, a))]


def _group(field: str) -> str:
    if field in _STRUCTS:
        return field
    if field.startswith("n") and "_" not in field:
        return "sizes"
    return field.split("_", 1)[0]


def model_parts(model: mujoco.MjModel) -> dict[str, str]:
    """Content hashes of a compiled model, one per group of fields (16 hex each).

    Groups are the ``MjModel`` field prefixes (``body``, ``geom``, ``mesh``, ``jnt``,
    ``actuator``, ...), ``sizes`` (the ``n*`` counts) and the option structs ``opt``, ``vis``,
    ``stat``. File paths (``paths``, ``npaths``, ``*_pathadr``, ``nbuffer``) are left out: the
    fingerprint does not depend on where the meshes were read from.
    """
    hashes: dict[str, Any] = {}
    for field in _public_fields(model):
        if field in _PATH_FIELDS or field.endswith("_pathadr"):
            continue
        group = _group(field)
        _feed(hashes.setdefault(group, hashlib.sha256()), field, getattr(model, field))
    return {group: h.hexdigest()[:16] for group, h in sorted(hashes.items())}


def fingerprint_of_parts(parts: Mapping[str, str]) -> str:
    """The fingerprint (sha256 hex) of :func:`model_parts`."""
    text = json.dumps(dict(parts), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def model_fingerprint(model: mujoco.MjModel) -> str:
    """sha256 (hex) of the compiled model's content, file paths excluded (:func:`model_parts`)."""
    return fingerprint_of_parts(model_parts(model))


def parts_differing(stored: Mapping[str, str], model: mujoco.MjModel) -> list[str]:
    """The groups of :func:`model_parts` in which ``model`` differs from ``stored`` parts."""
    now = model_parts(model)
    return sorted(k for k in set(stored) | set(now) if stored.get(k) != now.get(k))


def mismatch_message(
    skill: str, stored_parts: str, model: mujoco.MjModel, stage: str = "held_states"
) -> str:
    """One line for a library whose fingerprint is not ``model``'s: what differs, the remedy.

    Args:
        skill: the library's skill.
        stored_parts: the library's :attr:`HeldStateLibrary.parts` (JSON; may be empty).
        model: the model the current upstream artifacts build.
        stage: the stage that wrote the library (the one to rerun).
    """
    if stored_parts:
        what = "it differs in: " + ", ".join(parts_differing(json.loads(stored_parts), model))
    else:
        what = "its library predates content fingerprints"
    return (
        f"held states of {skill} were captured in another MuJoCo model than the current "
        f"decompose/contacts artifacts and hand assets build ({what}); rerun "
        f"`python -m pipeline.stage {stage} --force`"
    )


def capture_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The state vector of ``data`` (:data:`STATE_SPEC`).  # (n_state,)"""
    out = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    mujoco.mj_getState(model, data, out, STATE_SPEC)
    return out


def restore_state(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    state: np.ndarray,
    fingerprint: str | None = None,
    model_print: str | None = None,
) -> None:
    """Write a state vector into ``data`` and recompute the derived quantities (``mj_forward``).

    Args:
        model: the model.
        data: its data.
        state: a vector from :func:`capture_state`.  # (n_state,)
        fingerprint: the fingerprint the state was stored with; checked against ``model``
            when given.
        model_print: ``model``'s own fingerprint when the caller already has it (a cached
            scene), so a loop of restores does not hash the model each time; None: computed.

    Raises:
        FingerprintMismatch: the state belongs to another model.
        LibraryError: the state has the wrong size for this model.
    """
    if fingerprint is not None:
        actual = model_print if model_print is not None else model_fingerprint(model)
        if actual != fingerprint:
            raise FingerprintMismatch(
                f"held state belongs to model {fingerprint[:12]}, not to this model "
                f"({actual[:12]}); rebuild the scene with the object, hand and sim params the "
                "state was made with"
            )
    size = mujoco.mj_stateSize(model, STATE_SPEC)
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (size,):
        raise LibraryError(f"state has shape {state.shape}; this model needs ({size},)")
    mujoco.mj_resetData(model, data)
    mujoco.mj_setState(model, data, state, STATE_SPEC)
    # warm start is restored by mj_setState; mj_forward fills positions, contacts and forces
    # without touching the state, so the next mj_step is the one the original rollout took
    qacc_warmstart = data.qacc_warmstart.copy()
    mujoco.mj_forward(model, data)
    data.qacc_warmstart[:] = qacc_warmstart


class HeldStateLibrary(NamedTuple):
    """The held states of one skill (rows = states).

    Attributes:
        skill: Task-A skill name.
        object_id: the object held.
        fingerprint: fingerprint of the model every state belongs to.
        state: state vectors.  # (N, n_state)
        reference: reference action (wrist + finger targets) held.  # (N, n_action)
        finger_q: finger joint angles [rad].  # (N, J)
        object_pose: object pose (x, y, z, qw, qx, qy, qz).  # (N, 7)
        in_contact: per-finger contact flags.  # (N, F)
        finger_force: per-finger normal force on the object [N].  # (N, F)
        translation: disturbance-test displacement per direction [m].  # (N, 6)
        rotation: disturbance-test rotation per direction [rad].  # (N, 6)
        config_id: id of the grasp configuration each state came from.  # (N,)
        parts: JSON of the model's :func:`model_parts` (names what differs on a mismatch;
            empty in libraries written before content fingerprints).
    """

    skill: str
    object_id: str
    fingerprint: str
    state: np.ndarray
    reference: np.ndarray
    finger_q: np.ndarray
    object_pose: np.ndarray
    in_contact: np.ndarray
    finger_force: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    config_id: np.ndarray
    parts: str = ""

    @property
    def size(self) -> int:
        """Number of states."""
        return int(self.state.shape[0])


def library_from_states(
    skill: str, object_id: str, stored: list[Mapping[str, Any]], parts: str = ""
) -> HeldStateLibrary:
    """A library of stored states: each a mapping with the :data:`ARRAY_FIELDS` and
    ``fingerprint`` (that of the first; none: an empty library)."""
    fingerprint = stored[0]["fingerprint"] if stored else ""
    arrays = {}
    for name in ARRAY_FIELDS:
        values = [s[name] for s in stored]
        arrays[name] = np.asarray(values) if values else np.zeros((0,))
    return HeldStateLibrary(skill, object_id, fingerprint, **arrays, parts=parts)


def save_library(path: Path, lib: HeldStateLibrary) -> None:
    """Write a library to ``path`` (.npz)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {name: np.asarray(getattr(lib, name)) for name in ARRAY_FIELDS}
    meta = np.array([lib.skill, lib.object_id, lib.fingerprint, lib.parts])
    with open(path, "wb") as fh:
        np.savez(fh, meta=meta, **arrays)


def load_library(path: Path, allow_empty: bool = False) -> HeldStateLibrary:
    """Read a library written by :func:`save_library`.

    Args:
        path: the .npz file.
        allow_empty: return a library without states instead of raising.

    Raises:
        LibraryError: the file is missing, malformed, or holds no state.
    """
    path = Path(path)
    if not path.is_file():
        raise LibraryError(f"held-state library {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = [str(x) for x in z["meta"]]
            arrays = {name: z[name] for name in ARRAY_FIELDS}
    except (KeyError, ValueError, OSError) as exc:
        raise LibraryError(f"held-state library {str(path)!r} is malformed: {exc}") from None
    parts = meta[3] if len(meta) > 3 else ""
    lib = HeldStateLibrary(meta[0], meta[1], meta[2], **arrays, parts=parts)
    if lib.size == 0 and not allow_empty:
        raise LibraryError(
            f"held-state library {str(path)!r} of skill {lib.skill!r} is empty: no grasp passed "
            "the disturbance test (see the held_states manifest's rejection reasons)"
        )
    return lib
