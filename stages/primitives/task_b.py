"""Task-B primitive skills (issue 27): filled in by the skill library work."""

from __future__ import annotations

__all__ = ["ENVS", "EXPERTS"]

ENVS: dict = {}
"""Skill name -> environment factory."""

EXPERTS: dict = {}
"""Skill name -> scripted expert class."""
