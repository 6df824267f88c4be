"""The one family of slamstop errors.

Every error the library raises on bad input derives from :class:`SlamstopError`; the CLI turns
them into a one-line message and exit code 2.
"""

from __future__ import annotations

__all__ = ["SlamstopError", "FormatError", "GraphError", "ConfigError"]


class SlamstopError(Exception):
    """Base class of all slamstop errors."""


class FormatError(SlamstopError, ValueError):
    """A file (or a field in it) is malformed.

    The message names the file and, where there is one, the line: ``path:line: what``.
    """

    def __init__(self, message: str, path: object | None = None, line: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.detail = message
        where = ""
        if self.path is not None:
            where = f"{self.path}:{line}: " if line is not None else f"{self.path}: "
        super().__init__(where + message)


class GraphError(SlamstopError, ValueError):
    """A pose graph cannot be used as asked (disconnected, unknown node, bad information...)."""


class ConfigError(SlamstopError, ValueError):
    """A configuration value or a specification string is invalid."""
