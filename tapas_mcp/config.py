"""Settings from environment variables (and an optional TOML config file).

Environment names are part of the public interface (README "Configuration"):

========================  =====================================================  ===============
variable                  meaning                                                default
========================  =====================================================  ===============
TAPAS_HOME                data directory (workspaces DB, memory, indexes)        user data dir
TAPAS_CONFIG              path of a TOML config file (keys = lower-case names     $TAPAS_HOME/config.toml
                          without the ``TAPAS_`` prefix, e.g. ``sandbox_wall_s``)
TAPAS_SANDBOX_MODE        ``strict`` (every OS layer required, fail closed),      strict
                          ``best_effort`` (use what the kernel offers, report
                          what is missing), ``off`` (tests/dev only: no OS layer)
TAPAS_SANDBOX_WORKERS     pre-forked zygotes kept warm                            2
TAPAS_SANDBOX_CPU_S       CPU seconds per code job                                10
TAPAS_SANDBOX_WALL_S      wall seconds per code job                               20
TAPAS_SANDBOX_MEMORY_MB   address-space limit per code job                        1024
TAPAS_PLANNER_TIMEOUT_S   default planner timeout                                 60
TAPAS_PLANNER_MEMORY_MB   address-space limit per planner job                     4096
TAPAS_MAX_CODE_BYTES      max size of one code part                               200000
TAPAS_MAX_PDDL_BYTES      max size of one PDDL text                               2000000
TAPAS_MAX_CONCURRENCY     concurrent heavy tool calls before answering "busy"     4
========================  =====================================================  ===============
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from tapas_mcp.errors import ConfigError

__all__ = ["Settings", "load_settings"]

SandboxMode = Literal["strict", "best_effort", "off"]


def _default_home() -> Path:
    try:
        from platformdirs import user_data_dir

        return Path(user_data_dir("tapas-mcp", appauthor=False))
    except Exception:  # pragma: no cover - platformdirs is a dependency
        return Path.home() / ".local" / "share" / "tapas-mcp"


@dataclass(frozen=True)
class Settings:
    home: Path = field(default_factory=_default_home)
    sandbox_mode: SandboxMode = "strict"
    sandbox_workers: int = 2
    sandbox_cpu_s: int = 10
    sandbox_wall_s: float = 20.0
    sandbox_memory_mb: int = 1024
    planner_timeout_s: float = 60.0
    planner_memory_mb: int = 4096
    max_code_bytes: int = 200_000
    max_pddl_bytes: int = 2_000_000
    max_concurrency: int = 4

    @property
    def db_path(self) -> Path:
        return self.home / "workspaces.sqlite3"

    def with_(self, **changes: Any) -> "Settings":
        return replace(self, **changes)


_CASTS = {int: int, float: float, str: str}


def _coerce(name: str, typ: Any, raw: Any) -> Any:
    if name == "home":
        return Path(os.path.expanduser(str(raw)))
    if name == "sandbox_mode":
        if raw not in ("strict", "best_effort", "off"):
            raise ConfigError(
                f"TAPAS_SANDBOX_MODE must be strict, best_effort or off, not {raw!r}",
                hint="unset it to get the safe default 'strict'",
            )
        return raw
    caster = {"int": int, "float": float}.get(typ if isinstance(typ, str) else getattr(typ, "__name__", ""), str)
    try:
        value = caster(raw)
    except (TypeError, ValueError):
        raise ConfigError(f"setting {name} must be a {caster.__name__}, got {raw!r}") from None
    if isinstance(value, (int, float)) and value <= 0:
        raise ConfigError(f"setting {name} must be positive, got {raw!r}")
    return value


def load_settings(env: dict[str, str] | None = None, **overrides: Any) -> Settings:
    """Build settings: defaults < config file < environment < explicit overrides."""
    env = dict(os.environ if env is None else env)
    values: dict[str, Any] = {}
    home_raw = overrides.get("home") or env.get("TAPAS_HOME")
    home = Path(os.path.expanduser(str(home_raw))) if home_raw else _default_home()
    cfg_path = Path(env.get("TAPAS_CONFIG") or home / "config.toml")
    if cfg_path.is_file():
        try:
            data = tomllib.loads(cfg_path.read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"cannot read config file {cfg_path}: {exc}") from None
        values.update({k: v for k, v in data.items() if not isinstance(v, dict)})
    for f in fields(Settings):
        key = "TAPAS_" + f.name.upper()
        if key in env and env[key] != "":
            values[f.name] = env[key]
    values.update(overrides)
    values["home"] = home
    known = {f.name: f.type for f in fields(Settings)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f"unknown settings: {', '.join(unknown)}", hint=f"known: {', '.join(sorted(known))}")
    return Settings(**{k: _coerce(k, known[k], v) for k, v in values.items()})
