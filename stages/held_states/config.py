"""Configuration of the held_states stage (frozen dataclasses validated by field metadata)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.held.skills import SKILLS, SkillError

__all__ = ["DisturbanceParams", "GraspPhases", "HeldStatesConfig", "HeldStatesConfigError"]


class HeldStatesConfigError(ValueError):
    """A held_states parameter out of range."""


@dataclass(frozen=True)
class GraspPhases(Validated, section="held_states.phases", error=HeldStatesConfigError):
    """Timing and shaping of approach, close and squeeze, lift, tilt and hold."""

    approach: tuple[float, float, float] = param(
        (0.0, 0.0, 0.04), "Wrist offset of the start pose from the grasp pose, world [m]."
    )
    preshape: float = param(
        0.3, "Start finger targets: fraction of the way from open to the grasp.", range=(0.0, 1.0)
    )
    approach_seconds: float = param(0.3, "Duration of the approach [s].", range=(0.01, 5.0))
    close_seconds: float = param(0.3, "Duration of close and squeeze [s].", range=(0.01, 5.0))
    squeeze: float = param(
        0.3, "Finger targets continue this far past the grasp, per finger [rad].", range=(0, 1.5)
    )
    wrap_free_fingers: bool = param(
        True,
        "Fingers a contacts grasp does not place close too: their targets are the neutral "
        "pose (then squeezed past it), so they wrap around the object as in a power grasp.",
    )
    settle_seconds: float = param(0.15, "Hold after squeezing, before lifting [s].", range=(0, 5))
    lift_seconds: float = param(0.5, "Duration of the lift [s].", range=(0.01, 5.0))
    tilt_seconds: float = param(0.5, "Duration of the tilt (PourMug) [s].", range=(0.01, 5.0))
    hold_seconds: float = param(0.3, "Hold before storing the state [s].", range=(0.01, 5.0))
    max_start_depth: float = param(
        0.004, "Most penetration allowed in the start pose [m].", range=(0.0, 0.05)
    )
    contact_force: float = param(
        0.05, "Normal force above which a finger counts as touching [N].", range=(0.0, 10.0)
    )
    min_fingers: int = param(
        2, "Fingers that must touch the object to count as a grasp.", range=(1, 5)
    )
    min_lift_fraction: float = param(
        0.7, "The object must rise at least this fraction of the lift height.", range=(0.0, 1.0)
    )
    max_hold_drift: float = param(
        0.01, "Most object motion during the final hold [m].", range=(0.0, 0.5)
    )


@dataclass(frozen=True)
class DisturbanceParams(Validated, section="held_states.disturbance", error=HeldStatesConfigError):
    """The disturbance test (DexGraspBench style): one push along each of +-x, +-y, +-z."""

    force_scale: float = param(
        0.5, "Push magnitude in units of the object's weight (m g).", range=(0.0, 20.0)
    )
    seconds: float = param(0.5, "Duration of each push [s].", range=(0.01, 10.0))
    max_translation: float = param(
        0.05, "Pass: object moves less than this per push [m].", range=(0.0, 1.0)
    )
    max_rotation_deg: float = param(
        15.0, "Pass: object turns less than this per push [deg].", range=(0.0, 180.0)
    )
    recheck_jitter: float = param(
        0.1, "Re-check: push magnitude jittered by up to this fraction.", range=(0.0, 1.0)
    )


@dataclass(frozen=True)
class HeldStatesConfig(Validated, section="held_states", error=HeldStatesConfigError):
    """Every parameter of the held_states stage; the defaults are params.yaml's default profile.

    The scene (hand, table, simulation options) is the contacts stage's (``contacts.hand``,
    ``contacts.table``, ``contacts.sim``), so the grasps run in the model they were made in.
    """

    skills: tuple[str, ...] = param(tuple(SKILLS), "Task-A skills to collect held states for.")
    objects: dict[str, str] = param(
        {}, "Per-skill object override, e.g. {PickCan: can_large} or a YCB id (default: catalog)."
    )
    grasp_source: str = param(
        "ik_seed",
        "Where grasps come from: the contacts artifact's configurations of contacts_mode, or "
        "thumb-opposed IK seed grasps (stages.held_states.seed_grasps) in the same scene.",
        choices=("contacts", "ik_seed"),
    )
    contacts_mode: str = param(
        "hold",
        "With grasp_source contacts: the contacts mode whose rows are the grasps (hold: the "
        "retention grasps, thumb held opposing; grasp: DexMove's free-thumb pinches).",
        choices=("hold", "grasp"),
    )
    seed_skills: tuple[str, ...] = param(
        ("PickStick",),
        "Skills whose grasps are IK seed grasps even with grasp_source contacts: for objects "
        "the hand cannot hold pad to pad (the seeds may grip with the thumb's distal side, off "
        "its tactile pad, which the contacts stage's acceptance rules out).",
    )
    max_attempts: int = param(
        64,
        "Grasp configurations tried per skill (the first ones contacts has); every one "
        "that passes is stored.",
        range=(1, 1_000_000),
    )
    chunk_size: int = param(8, "Grasp attempts per work item.", range=(1, 4096))
    phases: GraspPhases = param(GraspPhases(), "Grasp execution phases.")
    disturbance: DisturbanceParams = param(DisturbanceParams(), "Disturbance test.")
    mcap_samples: int = param(
        1,
        "Disturbance tests per shard (of its first stored states) also written as MCAP "
        "under mcap/.",
        range=(0, 10_000),
    )
    num_shards: int = param(1, "Shards the attempt chunks are split into.", range=(1, 10_000))
    seed: int = param(0, "Base seed.", range=(0, 2**31 - 1))

    def check(self) -> None:
        for name in self.skills:
            if name not in SKILLS:
                raise SkillError(f"unknown Task-A skill {name!r}; valid skills: {sorted(SKILLS)}")
        for name in self.seed_skills:
            if name not in SKILLS:
                raise SkillError(
                    f"seed_skills: unknown skill {name!r}; valid skills: {sorted(SKILLS)}"
                )
        for name in self.objects:
            if name not in SKILLS:
                raise SkillError(f"objects: unknown skill {name!r}; valid skills: {sorted(SKILLS)}")
        if not self.skills:
            raise HeldStatesConfigError(f"skills must name at least one of {sorted(SKILLS)}")
