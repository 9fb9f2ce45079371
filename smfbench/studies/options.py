"""The options every study command passes down (`--jobs`, `--trials`, `--resume`, ...), as one."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RunOptions:
    """How to run a study, sweep, map, frontier or falsification: built once per command.

    `overrides` are the `--set KEY=VALUE` strings in order; `trials` (`--trials`) comes after
    them when a config is loaded. `force`, `save_steps` and `controllers` are the `run` (and
    `filter`) command's; a grid leaves them at their defaults.
    """

    jobs: int | None = None
    trials: int | None = None
    resume: bool = False
    force: bool = False
    backend: str = "loky"
    progress: bool = True
    overrides: tuple[str, ...] = ()
    save_steps: int = 0
    controllers: tuple[str, ...] | None = None

    def __post_init__(self) -> None:  # lists in, tuples kept: the options stay immutable
        object.__setattr__(self, "overrides", tuple(self.overrides))
        if self.controllers is not None:
            object.__setattr__(self, "controllers", tuple(self.controllers))

    def config_overrides(self) -> list[str]:
        """What loads a config: the `--set` overrides, then `trials=N` if `--trials` was given."""
        return [*self.overrides, *([f"trials={self.trials}"] if self.trials else [])]

    def controller_names(self) -> list[str] | None:
        """`--controllers` as a list (None: every controller of the config)."""
        return list(self.controllers) if self.controllers is not None else None
