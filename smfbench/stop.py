"""The stop signal a command received (Ctrl-C's SIGINT or a scheduler's SIGTERM), shared by
the CLI's handler and the fan-in loops.

A handler's KeyboardInterrupt lands in whatever frame the main thread is running, and a frame
may swallow it (a library's `except BaseException`, a finaliser); the recorded signal does not
get lost: the fan-in loops raise KeyboardInterrupt again at their next result.

Both raise `Stopped`, a KeyboardInterrupt of the command's own: CPython marks a plain
KeyboardInterrupt that leaves a string `exec`/`eval` (cma's options, dataclass and namedtuple
creation) as unhandled even when it is caught later, and `python -m` then ends the process
by SIGINT in place of the exit code chosen; it asks the exception's exact type."""

from __future__ import annotations

import signal

_received: list[int] = []


class Stopped(KeyboardInterrupt):
    """A stop signal's KeyboardInterrupt (caught as any KeyboardInterrupt)."""


def request_stop(signum: int) -> None:
    """Record a stop signal (called from its handler)."""
    _received.append(signum)


def raise_if_stopped() -> None:
    """KeyboardInterrupt if a stop signal has been received."""
    if _received:
        raise Stopped


def interrupt_exit() -> int:
    """The exit code of an interrupted command: 128 + the signal's number (130 after Ctrl-C,
    143 after SIGTERM); 130 when no signal was recorded (a KeyboardInterrupt of its own)."""
    return 128 + int(_received[0] if _received else signal.SIGINT)
