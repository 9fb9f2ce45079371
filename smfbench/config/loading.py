"""Loading a study config: the YAML file read with one clear error per problem, validated as
written, then again with the `--set` overrides applied."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from smfbench.config.overrides import apply_overrides, parse_overrides
from smfbench.config.schema import FilterConfig, NavigationConfig, Strict
from smfbench.errors import ConfigError


def read_yaml(path: Path) -> dict:
    """Read a YAML mapping, with one clear error for a missing, unreadable or malformed file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read file ({exc.__class__.__name__}: {exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{path}: YAML syntax error{where}: {problem}") from None
    if data is None:
        raise ConfigError(f"{path}: the file is empty (or only comments): no scenario to run")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping of keys, got {type(data).__name__}")
    return data


def _format_validation(path: Path | str, exc: ValidationError) -> str:
    errors = exc.errors()
    first = errors[0]
    loc = ".".join(str(p) for p in first["loc"]) or "(top level)"
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    msg = msg.removeprefix("Value error, ")
    more = f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    if not first["loc"] and msg.split(":")[0].replace("[", ".").split(".")[0] in (
        "controllers",
        "filters",
    ):  # a cross-field check that names its own field, e.g. controllers[2].smf.key
        return f"{path}: field {msg}" + (more if len(errors) > 1 else "")
    return f"{path}: field '{loc}': {msg}" + (more if len(errors) > 1 else "")


def validate(model: type[Strict], data: dict, source: Path | str) -> Any:
    """Validate a raw mapping into `model`, raising ConfigError naming the file and field."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation(source, exc)) from None


def load_navigation(path: Path, overrides: list[str] | None = None) -> NavigationConfig:
    """Load and validate a navigation study config: the file as written, then with overrides."""
    raw = read_yaml(path)
    validate(NavigationConfig, raw, path)
    return validate(NavigationConfig, apply_overrides(raw, parse_overrides(overrides or [])), path)


def load_filter(path: Path, overrides: list[str] | None = None) -> FilterConfig:
    """Load and validate a filter study config: the file as written, then with overrides."""
    raw = read_yaml(path)
    validate(FilterConfig, raw, path)
    return validate(FilterConfig, apply_overrides(raw, parse_overrides(overrides or [])), path)
