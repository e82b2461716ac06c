"""Exceptions the framework turns into one-line messages and exit codes."""

__all__ = ["DexforgeError", "UsageError", "ConfigError", "InputError", "ArtifactError"]


class DexforgeError(Exception):
    """Base class: an error whose message is shown to the user as one line."""

    exit_code = 1


class UsageError(DexforgeError, ValueError):
    """Bad command line: unknown stage, shard out of range, bad flag value."""

    exit_code = 2


class ConfigError(UsageError):
    """Bad parameters: unknown section or key, wrong type, value out of range."""


class InputError(DexforgeError, ValueError):
    """Bad input data (a corrupt mesh, an invalid hand spec) found while a stage runs."""


class ArtifactError(DexforgeError, ValueError):
    """A missing, partial, stale or tampered artifact; the message names the file."""
