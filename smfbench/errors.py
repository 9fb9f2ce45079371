"""Errors a user can cause (the CLI prints them as one line and exits with code 2), and the
Ctrl-C signal of a study (exit 130)."""

from __future__ import annotations


class UserError(Exception):
    """A problem with the user's input or environment (not a bug)."""


class ConfigError(UserError):
    """A scenario file that cannot be read or does not validate."""


class ResultsError(UserError):
    """A results folder that is missing, unreadable or inconsistent."""


class StudyInterrupted(Exception):  # noqa: N818 - a signal, not an error
    """Ctrl-C during a study: every finished trial is kept."""
