"""Parameters of the synthesize stage (DexMove's trajectory synthesis)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param

__all__ = ["SynthesizeConfig"]


@dataclass(frozen=True)
class SynthesizeConfig(Validated, section="synthesize"):
    """Every parameter of the synthesize stage; the defaults are params.yaml's default profile."""

    num_shards: int = param(
        4, "Shards over the push-mode contact configurations.", range=(1, 100_000)
    )
    seed: int = param(0, "Base seed; per-configuration seeds derive from (seed, config index).")
    configs_per_object: int = param(
        0,
        "Push configurations used per object (0 = all in the contacts artifact).",
        range=(0, 10_000_000),
    )
    chunk_size: int = param(4, "Contact configurations per work item.", range=(1, 4096))
    # --- the push ---------------------------------------------------------------------------
    distance: float = param(
        0.09, "Travel distance of the wrist [m] (paper: 0.5).", range=(0.01, 2.0)
    )
    speed: float = param(0.20, "Wrist speed during the push [m/s].", range=(0.01, 2.0))
    settle_time: float = param(0.10, "Hold time before the push [s].", range=(0.0, 2.0))
    press_depth: float = param(
        0.004,
        "Extra wrist travel into the object during settling [m] (builds contact force).",
        range=(0.0, 0.03),
    )
    direction_spread: float = param(
        60.0,
        "Push directions are drawn within +-this angle of the contacts' inward normal [deg].",
        range=(0.0, 180.0),
    )
    yaw_range: float = param(
        90.0,
        "Wrist yaw over the push, drawn per attempt from U(-this, this) [deg]; the hand "
        "turns about the object's vertical axis while it translates (0 = translation only).",
        range=(0.0, 180.0),
    )
    attempts: int = param(
        32, "Push directions tried per configuration (rejection sampling).", range=(1, 256)
    )
    pushes_per_config: int = param(
        8,
        "Accepted pushes kept per configuration (each its own direction and yaw; the attempts "
        "stop once this many are accepted).",
        range=(1, 256),
    )
    segments: int = param(
        4, "Rollout segments (checks between them end failed pushes early).", range=(1, 64)
    )
    # --- acceptance ---------------------------------------------------------------------------
    slip_tolerance: float = param(
        0.01, "Largest drift of a contacting pad relative to the object [m].", range=(1e-4, 0.2)
    )
    contact_tolerance: float = param(
        0.003,
        "A contacting pad must stay within this distance of the surface [m].",
        range=(0.0, 0.05),
    )
    max_tilt: float = param(
        15.0, "Largest object tilt before the push counts as tipped [deg].", range=(1.0, 90.0)
    )
    min_follow: float = param(
        0.7,
        "Object travel along the push direction / wrist travel (object moves with the hand).",
        range=(0.0, 1.0),
    )
    # --- labels -----------------------------------------------------------------------------------
    fps: float = param(20.0, "Recorded frames per second.", range=(1.0, 500.0))
    augment_sigmas: tuple[float, ...] = param(
        (0.0, 0.002),
        "Force augmentation: one episode per sigma; pads perturbed along the "
        "surface normal by N(0, sigma) [m] (0 = the unperturbed trajectory).",
        range=(0.0, 0.02),
    )
    wrist_weight: float = param(
        0.05, "IK regularizer weight of the wrist (high: fingers move instead).", range=(0.0, 10.0)
    )
    finger_weight: float = param(
        1e-3, "IK regularizer weight of the finger joints.", range=(0.0, 10.0)
    )
    ik_iterations: int = param(50, "Batched IK iterations per frame set.", range=(1, 1000))
    mcap_episodes: int = param(
        1, "Episodes per shard also written as MCAP (0 = none).", range=(0, 1000)
    )
