"""Config layers read from text: a YAML file, ``--set key=value`` flags and ``key=value``
assignments (``--env-kwargs``), each a mapping that :func:`aactool.config.resolve_config` merges
in precedence order; and :func:`absolute_paths`, which makes a layer's paths absolute before it
crosses into a Ray trial or actor. Every problem is a :class:`ConfigError` naming the entry and
saying how to fix it.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Mapping

import yaml

from .config import validate_mapping
from .errors import ConfigError


class _Loader(yaml.SafeLoader):
    """YAML 1.1 (PyYAML) reads ``1e-4`` as the string '1e-4' (its floats need a dot); this loader
    reads the YAML 1.2 float forms too, so ``actor_lr: 1e-4`` and ``--set actor_lr=1e-4`` are numbers."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist", "check the path passed to --config")
    try:
        data = yaml.load(p.read_text(), Loader=_Loader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"config file {str(p)!r} is not valid YAML{where}", "fix the YAML syntax") from exc
    if data is None:
        return {}
    return validate_mapping(data)


def parse_value(text: str) -> Any:
    """A ``--set``/``--env-kwargs`` value: YAML scalar syntax (1, 0.5, true, null, [1, 2], text)."""
    try:
        return yaml.load(text, Loader=_Loader) if text != "" else ""  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError:
        return text


def parse_assignments(items: list[str] | None, what: str) -> dict[str, Any]:
    """Parse ``key=value`` pairs (also comma-separated within one item)."""
    out: dict[str, Any] = {}
    for item in items or []:
        for part in _split_top_level(item):
            if "=" not in part:
                raise ConfigError(f"{what} entry {part!r} is not key=value", f"write e.g. {what} setpoint=100")
            key, _, value = part.partition("=")
            key = key.strip()
            if not key.isidentifier():
                raise ConfigError(f"{what} key {key!r} is not a valid name", "keys are Python identifiers")
            out[key] = parse_value(value.strip())
    return out


def _split_top_level(text: str) -> list[str]:
    """Split on commas not inside brackets, so ``a=[1, 2],b=3`` is two entries."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if cur.strip():
        parts.append(cur)
    return [p.strip() for p in parts if p.strip()]


def _set_dotted(mapping: dict[str, Any], key: str, value: Any) -> None:
    """``search_space.c.max=20`` -> nested assignment."""
    parts = key.split(".")
    cur = mapping
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
        if not isinstance(cur, dict):
            raise ConfigError(f"--set {key}: {p!r} is not a mapping", "use dotted keys only into mappings")
    cur[parts[-1]] = value


def parse_set_flags(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"--set entry {item!r} is not key=value", "write e.g. --set population=8")
        key, _, value = item.partition("=")
        _set_dotted(out, key.strip(), parse_value(value.strip()))
    return out


def absolute_paths(layer: Mapping[str, Any], base: str | Path | None = None) -> dict[str, Any]:
    """A config mapping whose paths are absolute (against ``base``, default the working directory):
    ``run_dir``, ``runs_root``, ``ray.storage_path``, and every ``env_kwargs`` string that names
    an existing file or folder. Applied on the driver to whatever crosses into a Ray trial or
    actor, whose working directory is not the user's (Tune runs each trial in a folder of its own)."""
    root = Path(base) if base is not None else Path.cwd()

    def absolute(value: Any) -> Any:
        return str((root / Path(value).expanduser()).resolve()) if isinstance(value, (str, Path)) else value

    out = dict(layer)
    for key in ("run_dir", "runs_root"):
        if out.get(key) is not None:
            out[key] = absolute(out[key])
    if isinstance(out.get("ray"), Mapping) and out["ray"].get("storage_path"):
        out["ray"] = {**out["ray"], "storage_path": absolute(out["ray"]["storage_path"])}
    if isinstance(out.get("env_kwargs"), Mapping):
        out["env_kwargs"] = {k: absolute(v) if isinstance(v, str) and v and not Path(v).is_absolute()
                             and (root / v).exists() else v for k, v in out["env_kwargs"].items()}
    return out
