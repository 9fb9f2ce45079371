"""Folder names taken from input (a config's `name`, sweep points, map cells): each must be one
safe path component, so a shared config cannot choose where its results land."""

from __future__ import annotations

import string

SAFE_CHARS = frozenset(string.ascii_letters + string.digits + "._-=,+:[]{}")
MAX_LENGTH = 255  # bytes of one path component on Linux, macOS and Windows file systems


def unsafe_reason(name: str) -> str | None:
    """Why `name` is not one safe path component (None when it is).

    Safe: 1 to 255 ASCII letters, digits and `._-=,+:[]{}`, not starting with `.` (so neither
    `.`, `..` nor a hidden folder); hence no separator, no `..` and never absolute.
    """
    if not isinstance(name, str) or not name:
        return "must not be empty"
    bad = sorted({c for c in name if c not in SAFE_CHARS})
    if bad:
        shown = ", ".join(repr(c) for c in bad)
        return (
            f"{name!r} is not one folder name (only letters, digits and ._-=,+:[]{{}}): "
            f"{shown} not allowed"
        )
    if name.startswith("."):
        return f"{name!r} must not start with '.' (not '.', '..' nor a hidden folder)"
    if len(name) > MAX_LENGTH:
        return f"{name[:40]!r}... is {len(name)} characters, above the limit of {MAX_LENGTH}"
    return None


def safe_component(name: str) -> str:
    """`name` itself if it is one safe path component, else ValueError saying why."""
    reason = unsafe_reason(name)
    if reason is not None:
        raise ValueError(reason)
    return name
