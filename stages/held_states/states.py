"""Held-state storage: MuJoCo state vectors with the fingerprint of the model they belong to.

A state is ``mj_getState(model, data, STATE_SPEC)``. ``STATE_SPEC`` is
``mjSTATE_INTEGRATION``: the full physics state (``mjSTATE_FULLPHYSICS``: time, qpos, qvel,
act, history, plugin and plastic state) plus the user inputs (ctrl, applied forces, mocap,
equality flags) and the solver warm start. The user inputs are what the controller was doing,
and the warm start is the previous step's acceleration that the solver starts from, so without
them a restored rollout is only close to, not bit-identical with, the original one.

The fingerprint of a model is the sha256 of its compiled binary (``mj_saveModel`` bytes). Two
builds of the same scene give the same bytes; a state restored into any other model is refused
with :class:`FingerprintMismatch`.

A library file (``held_states/<skill>.npz``) holds per state: the state vector, the reference
action (the grasp the fingers hold), finger joint angles, object pose, per-finger contact flags
and forces, the disturbance-test results, and the model fingerprint.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

__all__ = [
    "STATE_SPEC",
    "FingerprintMismatch",
    "HeldStateLibrary",
    "LibraryError",
    "capture_state",
    "load_library",
    "model_fingerprint",
    "restore_state",
    "save_library",
]

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""The state signature stored (full physics + user inputs + warm start)."""

_FIELDS = (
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


class LibraryError(ValueError):
    """A missing, empty or malformed held-state library."""


class FingerprintMismatch(LibraryError):
    """A state was restored into a model other than the one it was captured in."""


def model_fingerprint(model: mujoco.MjModel) -> str:
    """sha256 (hex) of the model's compiled binary (``mj_saveModel``)."""
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return hashlib.sha256(buf.tobytes()).hexdigest()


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
) -> None:
    """Write a state vector into ``data`` and recompute the derived quantities (``mj_forward``).

    Args:
        model: the model.
        data: its data.
        state: a vector from :func:`capture_state`.  # (n_state,)
        fingerprint: the fingerprint the state was stored with; checked against ``model``
            when given.

    Raises:
        FingerprintMismatch: the state belongs to another model.
        LibraryError: the state has the wrong size for this model.
    """
    if fingerprint is not None:
        actual = model_fingerprint(model)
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

    @property
    def size(self) -> int:
        """Number of states."""
        return int(self.state.shape[0])


def save_library(path: Path, lib: HeldStateLibrary) -> None:
    """Write a library to ``path`` (.npz)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {name: np.asarray(getattr(lib, name)) for name in _FIELDS}
    meta = np.array([lib.skill, lib.object_id, lib.fingerprint])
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
            arrays = {name: z[name] for name in _FIELDS}
    except (KeyError, ValueError, OSError) as exc:
        raise LibraryError(f"held-state library {str(path)!r} is malformed: {exc}") from None
    lib = HeldStateLibrary(meta[0], meta[1], meta[2], **arrays)
    if lib.size == 0 and not allow_empty:
        raise LibraryError(
            f"held-state library {str(path)!r} of skill {lib.skill!r} is empty: no grasp passed "
            "the disturbance test (see the held_states manifest's rejection reasons)"
        )
    return lib
