"""DexMove-Policy's hyperparameters (:class:`DexMoveConfig`): the train stage's shared settings
plus what the stage fills in; read by the policy and by its features (:mod:`.dexmove_features`)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import param
from stages.policies import flow
from stages.policies.common import PolicyConfigError, require
from stages.policies.settings import DexMoveSettings

__all__ = ["DexMoveConfig"]


@dataclass(frozen=True)
class DexMoveConfig(DexMoveSettings, section="DexMoveConfig", error=PolicyConfigError):
    """DexMove-Policy hyperparameters: the train stage's settings (:class:`DexMoveSettings`)
    and what the stage fills in."""

    n_joints: int = param(
        22, "Finger joints of the hand (16 or 22 for the hands in assets/).", range=(1, None)
    )
    n_fingers: int = param(5, "Fingers with a contact flag and a force.", range=(1, None))
    history: int = param(8, "H, history frames.", range=(1, None))
    future: int = param(8, "Tf, frames per action chunk.", range=(1, None))
    ff_mult: int = param(2, "Feed-forward width as a multiple of d_model.", range=(1, None))
    use_desired_forces: bool = param(True, "Condition on TaFo-Net's desired forces.")
    tactile_history: bool = param(
        True,
        "Condition on the measured contact flags and finger forces of the history (false: "
        "they are zeroed, the policy sees no tactile measurement).",
    )
    sampler: str = param("euler", "ODE sampler.", choices=flow.SAMPLERS)
    time_sampling: str = param(
        "uniform", "Flow-time distribution in training.", choices=flow.TIME_SAMPLINGS
    )
    dropout: float = param(
        0.0, "Dropout probability in the transformer layers, below 1.", range=(0.0, 1.0)
    )
    init_seed: int = param(0, "Seed of the parameter initialization.", range=(0, None))
    wrist_origin: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        "World position of the wrist at zero wrist action [m] (the scene's hand_pos; turns "
        "wrist slides into the object frame).",
    )

    def check(self) -> None:
        super().check()
        require(self.dropout < 1.0, "DexMoveConfig.dropout", self.dropout, "in [0, 1)")

    @property
    def state_dim(self) -> int:
        """Hand-state width: finger joints + wrist pose (6)."""
        return self.n_joints + 6

    @property
    def history_feature_dim(self) -> int:
        """Width of one history token's raw features."""
        wrist = 9 if self.object_frame else 6  # position + 6D rotation, or the joint values
        return self.n_joints + wrist + 2 + 2 + 7 + 2 * self.n_fingers
