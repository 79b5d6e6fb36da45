"""Errors a user can act on: each says what was wrong, where, and what to do."""

from __future__ import annotations


class FlexgraspError(Exception):
    """Base class of every error flexgrasp raises on purpose."""


class MeshError(FlexgraspError, ValueError):
    """A mesh file is missing, unreadable or geometrically unusable."""


class ModelFileError(FlexgraspError, FileNotFoundError):
    """A licensed model file (SMPL-X, MANO, ...) is missing or has the wrong format."""


class ConfigError(FlexgraspError, ValueError):
    """A configuration value or file is invalid."""
