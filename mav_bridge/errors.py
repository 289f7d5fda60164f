"""Errors of the I/O shell. Each names the file, the key or feature, and the value."""

from __future__ import annotations

__all__ = ["ConfigError", "UsageError"]


class ConfigError(ValueError):
    """A site, team or scenario file is wrong. The CLI prints it as one line and exits 2.

    Build it with the file, the key (dotted path or feature name) and the value
    so the user can find and fix the problem without reading our code.
    """

    def __init__(self, message: str, *, file=None, key: str | None = None, value=None):
        self.file = None if file is None else str(file)
        self.key = key
        self.value = value
        parts = []
        if self.file:
            parts.append(self.file)
        if key:
            parts.append(key)
        where = ": ".join(parts)
        text = f"{where}: {message}" if where else message
        if value is not None:
            text += f" (got {value!r})"
        super().__init__(text)


class UsageError(ValueError):
    """A bad command-line value. Printed as one line, exit code 2."""
