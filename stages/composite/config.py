"""Parameters of the composite evaluation stage (DexCompose's 16-pair evaluation)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.composite.methods import METHODS
from stages.composite.selection import SELECTOR_KINDS

__all__ = ["CompositeConfig", "CompositeConfigError", "SelectorStudy"]

SEED_PAIRS = (
    "GraspBall/OpenDoor",
    "GraspBall/TurnOnSwitch",
    "PickCan/OpenMicrowave",
    "PourMug/TurnOnSwitch",
)
"""The seed's four pairs of the mask-selector comparison."""


class CompositeConfigError(ValueError):
    """A composite parameter out of range or naming an unknown row, pair or selector."""


def _check_pair(name: str, where: str) -> None:
    parts = name.split("/")
    if len(parts) != 2 or not all(parts):
        raise CompositeConfigError(
            f"{where}: pair {name!r} must be '<TaskA>/<TaskB>', e.g. 'GraspBall/OpenDoor'"
        )


@dataclass(frozen=True)
class SelectorStudy(Validated, section="composite.selectors", error=CompositeConfigError):
    """Mask selectors compared on the seed's four pairs."""

    pairs: tuple[str, ...] = param(SEED_PAIRS, "Pairs of the comparison ('<TaskA>/<TaskB>').")
    kinds: tuple[str, ...] = param(
        SELECTOR_KINDS, "Selectors compared (release.selectors).", choices=SELECTOR_KINDS
    )
    methods: tuple[str, ...] = param(
        ("decomp",),
        "Rows rolled out with each selector's mask: decomp (no residuals) is fair for every "
        "mask; ours_zs uses the stabilizer trained on release's chosen mask (fair only there).",
        choices=("decomp", "ours_zs"),
    )
    choices_file: str = param(
        "assets/mask_choices/llm.json",
        'The external chooser\'s JSON {"<TaskA>/<TaskB>": "<mask digits>"} (relative: to the '
        "repository root); written from data/release/gathered/prompts.",
    )

    def check(self) -> None:
        for p in self.pairs:
            _check_pair(p, "composite.selectors.pairs")


@dataclass(frozen=True)
class CompositeConfig(Validated, section="composite", error=CompositeConfigError):
    """Every parameter of the composite stage; the defaults are params.yaml's default profile.

    Rollouts per (pair, row) = ``seeds`` x ``rollouts_per_seed`` (the seed: 8 x 32 = 256).
    """

    methods: tuple[str, ...] = param(
        tuple(m for m in METHODS if m != "no_finger"),
        "Rows (stages.composite.methods); no_finger needs mask-11111 residuals (compose.kinds).",
        choices=METHODS,
    )
    pairs: tuple[str, ...] = param(
        (), "Pairs to evaluate ('<TaskA>/<TaskB>'); empty: every pair the compose stage trained."
    )
    seeds: int = param(1, "Evaluation seeds per pair (the seed: 8).", range=(1, 1000))
    rollouts_per_seed: int = param(
        2, "Rollouts per evaluation seed and pair (the seed: 32).", range=(1, 100_000)
    )
    chunk_size: int = param(
        2,
        "Rollouts per work item: one Task A's rollouts for each of its pairs and rows, batched "
        "(does not change results).",
        range=(1, 4096),
    )
    selectors: SelectorStudy = param(SelectorStudy(), "The mask-selector comparison.")
    mcap_methods: tuple[str, ...] = param(
        ("frozen", "ours"),
        "Rows whose first rollout per pair is also written as MCAP.",
        choices=METHODS,
    )
    mcap_pairs: tuple[str, ...] = param(
        ("GraspBall/OpenDoor", "PourMug/TurnOnSwitch"),
        "Pairs whose first rollout of mcap_methods is also written as MCAP (empty: none).",
    )
    num_shards: int = param(1, "Shards over the work items.", range=(1, 100_000))
    seed: int = param(
        1000,
        "Base of the evaluation seeds (stages.composite.seeds: their own stream; never a "
        "training or demonstration seed).",
        range=(0, 2**31 - 1),
    )

    def check(self) -> None:
        for p in self.pairs:
            _check_pair(p, "composite.pairs")
        for p in self.mcap_pairs:
            _check_pair(p, "composite.mcap_pairs")
        if len(set(self.methods)) != len(self.methods):
            raise CompositeConfigError(f"composite.methods repeats a row: {list(self.methods)}")
