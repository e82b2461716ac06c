"""Dataset formats shared by stages (LeRobot-v3-like episode tables)."""

from stages.datasets.lerobot import (
    CODEBASE_VERSION,
    DatasetError,
    EpisodeDataset,
    Feature,
    write_episodes,
)

__all__ = ["CODEBASE_VERSION", "DatasetError", "EpisodeDataset", "Feature", "write_episodes"]
