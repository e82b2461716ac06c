"""Configuration of the decompose stage: one frozen dataclass, validated by field metadata.

The framework (:mod:`pipeline.schema`) validates types from the annotations and the
``range``/``choices`` metadata keys, whether the config is parsed or built directly, and uses
``help`` as documentation; :meth:`DecomposeConfig.check` adds the cross-field constraints.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.decompose.split import SplitSection

__all__ = ["DecomposeConfig", "SHAPE_FIELDS"]


@dataclass(frozen=True)
class DecomposeConfig(Validated, section="decompose"):
    """Every parameter of the decompose stage; the defaults are params.yaml's default profile."""

    # --- which objects -------------------------------------------------------------------
    source: str = param(
        "procedural",
        "Object source: the procedural catalog in assets/objects/ or a YCB root.",
        choices=("procedural", "ycb"),
    )
    ycb_root: str = param(
        "", "YCB root (<id>_<name>/<ycb_mesh>/textured.obj); '' = none. Needed for source=ycb."
    )
    objects: tuple[str, ...] = param((), "Object ids to include (empty = all, in catalog order).")
    scales: tuple[float, ...] = param(
        (1.25,),
        "Size augmentation: every selected object also at each of these uniform scale factors "
        "(same density, so mass grows with the cube), as object '<id>_x<percent>' (1.2 -> "
        "'_x120'), of the training objects only (split: a copy of a held-out object would "
        "serve nobody). Empty: the objects as they are.",
        range=(0.25, 4.0),
    )
    split: SplitSection = param(
        SplitSection(),
        "Object split, the one source train and evaluate read: validation and test objects "
        "(the rest trains; docs/experiments.md).",
    )
    num_shards: int = param(
        1, "Shards the object list is split into (objects are work items).", range=(1, 10_000)
    )
    ycb_mesh: str = param(
        "google_16k", "Which YCB mesh variant to read.", choices=("google_16k", "tsdf")
    )
    # --- mesh preparation ---------------------------------------------------------------
    units: str = param(
        "auto_reject",
        "Mesh units: 'm' trust metres, 'mm' convert from millimetres, 'auto_reject' reject a "
        "mesh that is plainly in millimetres, 'auto_convert' convert such a mesh (noted in props).",
        choices=("m", "mm", "auto_reject", "auto_convert"),
    )
    max_extent: float = param(
        1.5,
        "Largest plausible object extent in [m]; larger is taken as millimetres.",
        range=(0.05, 10.0),
    )
    min_extent: float = param(
        0.002, "Smallest plausible largest-extent of an object in [m].", range=(1e-4, 0.05)
    )
    decimate_faces: int = param(
        2000,
        "Target face count of the mesh given to CoACD (0 = no decimation).",
        range=(0, 1_000_000),
    )
    visual_faces: int = param(
        50_000,
        "Most faces of an object's stored mesh (visual.obj, which every scene loads; also the "
        "mesh its mass properties come from): a larger scan is reduced to it (vertex "
        "clustering, then quadric decimation) and props.json records its source_faces.",
        range=(1000, 5_000_000),
    )
    fill_grid: int = param(
        24,
        "Samples per axis of the winding-number grid used for open meshes' filled volume.",
        range=(8, 256),
    )
    # --- CoACD ----------------------------------------------------------------------------
    threshold: float = param(
        0.05, "CoACD concavity threshold (fraction of the bbox diagonal).", range=(0.01, 1.0)
    )
    max_convex_hull: int = param(
        24,
        "Convex hulls per object of the fixed pipeline (CoACD parts merged down to it); kept "
        "when their collision surface is within the fidelity bound, else the adaptive budget "
        "(up to hull_cap) takes over.",
        range=(1, 256),
    )
    fidelity_p95: float = param(
        2.0,
        "Fidelity bound: 95th percentile [mm] of the collision surface's distance to the scan "
        "surface, each way (props.json 'fidelity'; stages/decompose/fidelity.py).",
        range=(0.05, 100.0),
    )
    fidelity_max: float = param(
        6.0, "Fidelity bound: largest such distance [mm], each way.", range=(0.1, 500.0)
    )
    hull_cap: int = param(
        64,
        "Most convex hulls of an object the adaptive budget refines (merge='volume' only): "
        "merges that would add surface farther than fidelity_p95 from the scan are skipped "
        "while at most this many hulls remain.",
        range=(1, 256),
    )
    min_threshold: float = param(
        0.02,
        "Lowest CoACD threshold the adaptive budget re-decomposes an out-of-bound object at.",
        range=(0.005, 1.0),
    )
    refine_mcts_iterations: int = param(
        20,
        "CoACD MCTS iterations of the adaptive budget's re-decompositions (a lower threshold "
        "gives more, smaller parts, which need less search each).",
        range=(10, 2000),
    )
    threshold_step: float = param(
        0.7,
        "Factor the adaptive budget lowers the CoACD threshold by per refinement round.",
        range=(0.1, 0.95),
    )
    merge: str = param(
        "volume",
        "How hulls are merged down to max_convex_hull: 'volume' runs CoACD uncapped and without "
        "its merge pass, then merges the pair whose joint hull adds the least volume (keeps thin "
        "walls thin); 'coacd' uses CoACD's own concavity-based merge.",
        choices=("volume", "coacd"),
    )
    preprocess_mode: str = param(
        "off",
        "CoACD manifold preprocessing ('off' keeps thin walls; 'on'/'auto' remesh).",
        choices=("auto", "on", "off"),
    )
    preprocess_resolution: int = param(50, "CoACD preprocessing voxel resolution.", range=(20, 200))
    resolution: int = param(
        2000, "CoACD surface samples for the concavity metric.", range=(100, 100_000)
    )
    mcts_nodes: int = param(10, "CoACD MCTS child nodes per expansion.", range=(1, 100))
    mcts_iterations: int = param(60, "CoACD MCTS iterations.", range=(10, 2000))
    mcts_max_depth: int = param(2, "CoACD MCTS search depth.", range=(1, 8))
    max_ch_vertex: int = param(128, "Most vertices per convex hull.", range=(8, 1024))
    seed: int = param(
        0, "CoACD random seed (CoACD is deterministic given it).", range=(0, 2**31 - 1)
    )
    # --- physical properties ------------------------------------------------------------------
    density: float = param(
        500.0,
        "Density in [kg/m^3] for objects without a catalog mass/density.",
        range=(1.0, 25_000.0),
    )
    mass: float = param(
        0.0,
        "Mass in [kg] for objects without a catalog mass/density (0 = from density).",
        range=(0.0, 100.0),
    )
    friction: float = param(
        0.8, "Sliding friction for objects without a catalog friction.", range=(0.0, 5.0)
    )
    # --- self-check ---------------------------------------------------------------------------
    settle_time: float = param(1.0, "Simulated drop-and-settle time in [s].", range=(0.1, 10.0))
    timestep: float = param(0.002, "Self-check simulation timestep in [s].", range=(1e-4, 0.01))
    sink_tolerance: float = param(
        0.002, "Largest allowed penetration of the plane after settling in [m].", range=(1e-5, 0.05)
    )
    settle_speed: float = param(
        0.05, "Largest linear speed in [m/s] counted as settled.", range=(1e-4, 1.0)
    )

    def check(self) -> None:
        if not isinstance(self.objects, tuple) or not all(isinstance(o, str) for o in self.objects):
            raise ValueError(f"decompose.objects must be a tuple of ids, got {self.objects!r}")
        if not isinstance(self.scales, tuple) or len(set(self.scales)) != len(self.scales):
            raise ValueError(f"decompose.scales must be distinct factors, got {self.scales!r}")
        if any(round(100 * s) == 100 for s in self.scales):
            raise ValueError(
                f"decompose.scales={list(self.scales)}: 1.0 is the object itself; list only the "
                "extra sizes"
            )
        if len({round(100 * s) for s in self.scales}) != len(self.scales):
            raise ValueError(
                f"decompose.scales={list(self.scales)}: factors must differ in percent "
                "(they name the variants '<id>_x<percent>')"
            )
        if self.source == "ycb" and not self.ycb_root:
            raise ValueError("decompose.ycb_root must be set when decompose.source='ycb'")
        if self.min_extent >= self.max_extent:
            raise ValueError(
                f"decompose.min_extent={self.min_extent} must be < max_extent={self.max_extent}"
            )
        if self.hull_cap < self.max_convex_hull:
            raise ValueError(
                f"decompose.hull_cap={self.hull_cap} must be >= max_convex_hull="
                f"{self.max_convex_hull}"
            )
        if self.fidelity_max < self.fidelity_p95:
            raise ValueError(
                f"decompose.fidelity_max={self.fidelity_max} must be >= fidelity_p95="
                f"{self.fidelity_p95}"
            )
        if 0 < self.decimate_faces < 200:
            raise ValueError(
                f"decompose.decimate_faces={self.decimate_faces} is too coarse; use 0 or >= 200"
            )


#: Fields that select objects but do not shape any object's output (excluded from cache keys).
_SELECTION_FIELDS = frozenset({"source", "ycb_root", "objects", "scales", "split", "num_shards"})

#: Fields that shape an object's output files (part of its cache key).
SHAPE_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(DecomposeConfig) if f.name not in _SELECTION_FIELDS
)
