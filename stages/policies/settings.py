"""The network settings the train stage exposes, each declared once.

``params.yaml``'s ``train.tafonet``, ``train.dexmove`` and ``train.contact`` sections derive from
these classes (adding their optimization and data settings), and so do the network configs
(``TaFoNetConfig``, ``DexMoveConfig``, ``ContactPolicyConfig``, adding what the train stage
fills in: the hand's sizes, the windows, the seed, the ablation switches). A default here is
the default profile's value.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import Validated, param
from stages.policies.errors import PolicyConfigError

__all__ = [
    "ANCHORS",
    "CONTACT_FRAMES",
    "WRIST_ROTATIONS",
    "ContactSettings",
    "DexMoveSettings",
    "TaFoNetSettings",
]

WRIST_ROTATIONS = ("euler", "world")
"""How DexMove-Policy offsets a generated wrist rotation from the last state."""
ANCHORS = ("none", "top", "back")
"""Frames of the contact policy's generated wrist position: the cloud's as given, its top, or
(with the goal frame) its back: the side a push toward the goal starts from."""
CONTACT_FRAMES = ("table", "goal")
"""The contact policy's scene frame: the table's axes as given, or turned so the goal points
along +x (``ContactPolicy`` module docstring)."""


def _divides(section: str, width: str, heads: str, cfg: object) -> None:
    w, h = getattr(cfg, width), getattr(cfg, heads)
    if w % h:
        raise PolicyConfigError(
            f"{section}.{width}={w} is invalid; expected a multiple of {heads}={h}"
        )


@dataclass(frozen=True)
class TaFoNetSettings(Validated, section="tafonet", error=PolicyConfigError):
    """TaFo-Net's width and depth (its two ablations share them)."""

    d_model: int = param(32, "Finger-token width.", range=(4, 4096))
    n_heads: int = param(
        2, "Attention heads of the finger-token layers (divides d_model).", range=(1, 64)
    )
    spatial_dim: int = param(
        16,
        "Marker-token width (the spatial encoder sees fingers x markers tokens per frame, so it "
        "dominates the cost).",
        range=(4, 1024),
    )
    spatial_heads: int = param(
        2, "Attention heads of the spatial encoder (divides spatial_dim).", range=(1, 64)
    )
    spatial_layers: int = param(1, "Transformer layers over the markers of a pad.", range=(1, 16))
    fusion_layers: int = param(1, "(cross-finger, causal temporal) layer pairs.", range=(1, 16))

    def check(self) -> None:
        _divides(self._section, "d_model", "n_heads", self)
        _divides(self._section, "spatial_dim", "spatial_heads", self)


@dataclass(frozen=True)
class DexMoveSettings(Validated, section="dexmove", error=PolicyConfigError):
    """DexMove-Policy's size, frames and training noise."""

    d_model: int = param(64, "Token width.", range=(4, 4096))
    n_heads: int = param(4, "Attention heads (divides d_model).", range=(1, 64))
    encoder_layers: int = param(2, "Condition-encoder layers.", range=(1, 32))
    decoder_layers: int = param(2, "Velocity-decoder layers.", range=(1, 32))
    sampler_steps: int = param(8, "Euler steps of the flow sampler at inference.", range=(1, 256))
    object_frame: bool = param(
        True,
        "Express poses and the generated wrist states in the current object frame (false: "
        "positions relative to the object, world axes).",
    )
    wrist_rotation: str = param(
        "world",
        "How generated wrist rotations are offset from the last state: world (the rotation "
        "vector of the turn, object-frame axes: a turn about the vertical is one coordinate; "
        "needs object_frame) or euler (x-y-z hinge-angle differences, which couple a vertical "
        "turn of a tilted hand into all three).",
        choices=WRIST_ROTATIONS,
    )
    hand_history: bool = param(
        True,
        "Condition on the hand-state history (false: every history token holds the current "
        "hand state; object poses, contacts and forces keep their history).",
    )
    history_noise: float = param(
        0.01,
        "DART-style training noise [rad]: each window's history finger joints shifted by one "
        "N(0, std) offset per joint plus N(0, std / 5) per frame, the targets taken from the "
        "shifted state, so the policy learns to steer back from its own drift (0: off).",
        range=(0.0, 1.0),
    )

    def check(self) -> None:
        _divides(self._section, "d_model", "n_heads", self)
        if self.wrist_rotation == "world" and not self.object_frame:
            raise PolicyConfigError(
                f"{self._section}.wrist_rotation=world needs {self._section}.object_frame=true "
                "(valid: 'euler' without object_frame)"
            )


@dataclass(frozen=True)
class ContactSettings(Validated, section="contact", error=PolicyConfigError):
    """The contact-building policy's size and wrist frame."""

    n_points: int = param(128, "Points per object cloud (hull vertices).", range=(8, 65_536))
    point_width: int = param(64, "PointNet per-point feature width.", range=(4, 4096))
    d_model: int = param(64, "Width of the condition and of the velocity MLP.", range=(4, 4096))
    n_blocks: int = param(2, "Residual FiLM blocks of the velocity MLP.", range=(1, 32))
    sampler_steps: int = param(10, "Euler steps of the flow sampler at inference.", range=(1, 256))
    anchor: str = param(
        "top",
        "Frame of the generated wrist position: 'top' relative to the object cloud's "
        "bounding-box centre (x, y) and highest point (z), so placements follow the object's "
        "size; 'back' (frame 'goal' only) as top but x at the cloud's lowest x, the side a "
        "push toward the goal starts from, so a push sits at the object's back whatever its "
        "size; 'none' the table frame as recorded.",
        choices=ANCHORS,
    )
    frame: str = param(
        "goal",
        "Scene frame of cloud, goal and hand: 'table' the table's axes as recorded; 'goal' "
        "the scene turned about the vertical through the cloud's centroid so the goal "
        "direction points along +x (the policy is then equivariant to turns of the scene, "
        "and every push or pinch toward a goal is one canonical placement).",
        choices=CONTACT_FRAMES,
    )
    score_weight: float = param(
        0.0,
        "Weight of the learned placement score's loss (a classifier of the policy's own "
        "training placements against copies of them pushed into the object, pulled off it, "
        "lifted or turned around it, trained with the flow; 0: no score). Evaluation may then "
        "draw several samples and keep the best scored (evaluate.contact_samples).",
        range=(0.0, 100.0),
    )

    def check(self) -> None:
        if self.anchor == "back" and self.frame != "goal":
            raise PolicyConfigError(
                f"{self._section}.anchor=back needs {self._section}.frame=goal (the goal's side "
                f"of the cloud); got frame {self.frame!r} (valid anchors there: none, top)"
            )
