"""Dataset formats shared by stages (LeRobot v3.0 episode datasets: writer, zero-copy reader)."""

from stages.datasets.lerobot import (
    CODEBASE_VERSION,
    DEFAULT_FEATURES,
    DatasetError,
    Feature,
    write_episodes,
)
from stages.datasets.reader import EpisodeDataset

__all__ = [
    "CODEBASE_VERSION",
    "DEFAULT_FEATURES",
    "DatasetError",
    "EpisodeDataset",
    "Feature",
    "write_episodes",
]
