"""The three-way object split (``decompose.split``): the one source every stage reads.

The decompose stage owns the object set, so it owns the split too: it builds the size
variants (``decompose.scales``) of training objects only (a copy of a validation or test
object would be trained on by nobody and evaluated by nobody), and the train and evaluate
stages read the split from the decompose artifact's config (``upstream["decompose"].config
.split``; :func:`stages.train.reader.object_split` applies it to the artifact's objects).
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param

__all__ = ["SplitSection", "TEST_OBJECTS"]

TEST_OBJECTS = ("brick", "mouse", "book_hardcover", "keyboard", "can_large", "can_small")
"""The paper's six test categories (Lego, mouse, book, keyboard, large can, small can) as
objects of the procedural catalog (assets/objects/catalog.yaml)."""


@dataclass(frozen=True)
class SplitSection(Validated, section="decompose.split"):
    """The three-way object split: ``validation`` and ``test`` objects are never trained on,
    every other object of the decompose artifact is a training object. A scaled copy
    (``<id>_x125``, decompose.scales) belongs to its base object's part; decompose makes
    copies of training objects only."""

    validation: tuple[str, ...] = param(
        ("bowl",),
        "Validation objects: never trained on; every evaluation setting is tuned on these "
        "(evaluate.split validation).",
    )
    test: tuple[str, ...] = param(
        TEST_OBJECTS,
        "Test objects: never trained on, never tuned on; evaluated once per change "
        "(evaluate.split test; docs/experiments.md).",
    )

    def check(self) -> None:
        for part in ("validation", "test"):
            ids = getattr(self, part)
            if len(set(ids)) != len(ids):
                raise ValueError(f"decompose.split.{part}={list(ids)} lists an object twice")
        both = sorted(set(self.validation) & set(self.test))
        if both:
            raise ValueError(
                f"decompose.split: {both} in both validation and test; the parts must be disjoint"
            )

    @property
    def held_out(self) -> tuple[str, ...]:
        """Every object no model trains on (validation, then test)."""
        return (*self.validation, *self.test)
