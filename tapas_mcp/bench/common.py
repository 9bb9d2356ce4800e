"""Shared helpers of the benchmarks (``bench llmp``, ``bench report``, ``bench adapt`` ...).

Stable API (other benchmark modules import these; change only additively):

* files: :func:`atomic_write_text`, :func:`atomic_write_json`, :func:`atomic_write_bytes`, :func:`read_json` — a write is
  ``tmp`` + ``fsync`` + ``rename``, so an interrupted run (Ctrl-C, kill) never leaves a torn file;
* :class:`RecordCache` — one JSON file per record key under a directory, so reruns resume;
* :class:`Progress` — ``[ 3/40   8%] ... | ETA 2m10s`` lines on stderr;
* configurations: :class:`ModelConfig`, :func:`parse_model_spec` (``name=...,provider=...,
  model=...,temperature=...``), :func:`expand_configs` (× temperatures), mapped onto the
  ``TAPAS_LLM_*`` settings of :mod:`tapas_mcp.llm.config` (keys never on the command line);
* :class:`ScriptBook` — a JSON script of scripted-LLM replies keyed by task path and agent (for
  smoke tests: the mechanics, never a claim about a model);
* :func:`parse_int_list` (``1-5,7``), :func:`parse_float_list`, :func:`open_runtime`, :func:`bench_settings`,
  :func:`usage_totals`, :func:`machine_info`, :class:`BenchError` (exit code 2 with a message);
* what a record says about a formulation (issue 14): :func:`formulation_fields` (assumptions and
  memories applied/declined of every generation), :func:`intent_fields` (the plan-intent check),
  :func:`by_agent` and :func:`without_check` (LLM calls and tokens with and without the check),
  :func:`formulation_counts` and :func:`median` for the reports.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import platform
import re
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

from tapas_mcp.config import Settings, load_settings
from tapas_mcp.errors import TapasError
from tapas_mcp.config import load_llm_config
from tapas_mcp.llm.config import ENV_FIELDS
from tapas_mcp.llm.exceptions import LLMAuthError, LLMBadResponse, LLMScriptExhausted, LLMTimeout, LLMUnavailable
from tapas_mcp.ops.runtime import Runtime

__all__ = [
    "EXIT_USAGE",
    "BenchError",
    "ModelConfig",
    "Progress",
    "RecordCache",
    "ScriptBook",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "bench_settings",
    "by_agent",
    "expand_configs",
    "fmt_num",
    "formulation_counts",
    "formulation_fields",
    "intent_fields",
    "median",
    "without_check",
    "format_duration",
    "machine_info",
    "open_runtime",
    "parse_float_list",
    "parse_int_list",
    "parse_model_spec",
    "read_json",
    "safe_name",
    "usage_totals",
]

#: exit status for bad arguments / nothing to run with (argparse uses 2 as well)
EXIT_USAGE = 2


class BenchError(Exception):
    """A benchmark cannot run as asked; ``main`` prints the message (and hint) and exits 2."""

    def __init__(self, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def report(self, prog: str, stream: TextIO | None = None) -> int:
        stream = stream or sys.stderr
        print(f"{prog}: {self.message}", file=stream)
        if self.hint:
            print(f"hint: {self.hint}", file=stream)
        return EXIT_USAGE


# ------------------------------------------------------------------------------------ files


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temp file in the same directory, fsync, rename)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=1, sort_keys=False, default=str) + "\n")


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; reports are ordinary files
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def read_json(path: str | Path) -> Any:
    """Parsed JSON, or ``BenchError`` saying which file is unreadable."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BenchError(f"cannot read {path}: {exc}") from None


_SAFE = re.compile(r"[^A-Za-z0-9._@+-]+")


def safe_name(text: str) -> str:
    """A file-name-safe version of ``text`` (config names become directories)."""
    out = _SAFE.sub("_", text.strip()).strip("._") or "x"
    return out[:80]


class RecordCache:
    """JSON records under ``root``, one file per key (a tuple of strings -> nested path).

    ``get`` returns ``None`` for a missing or unreadable file (a torn file cannot exist: writes
    are atomic), so a rerun recomputes exactly what is missing.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, *key: str) -> Path:
        if not key:
            raise ValueError("empty record key")
        *dirs, last = (safe_name(k) for k in key)
        return self.root.joinpath(*dirs, last + ".json")

    def get(self, *key: str) -> dict | None:
        p = self.path(*key)
        if not p.is_file():
            return None
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def put(self, record: dict, *key: str) -> Path:
        return atomic_write_json(self.path(*key), record)

    def all(self) -> list[dict]:
        """Every record under the root (sorted by path)."""
        out = []
        for p in sorted(self.root.rglob("*.json")):
            with contextlib.suppress(OSError, ValueError):
                data = json.loads(p.read_text(encoding="utf-8"))
                if isinstance(data, dict):
                    out.append(data)
        return out


# ------------------------------------------------------------------------------------ progress


def format_duration(seconds: float | None) -> str:
    if seconds is None or math.isnan(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Progress lines with an ETA on stderr (thread-safe).

    The ETA extrapolates the wall time per *computed* item (cached items cost nothing) to the
    items still to do, which accounts for parallel workers automatically.
    """

    def __init__(self, total: int, *, label: str = "", stream: TextIO | None = None, enabled: bool = True) -> None:
        self.total = total
        self.label = label
        self.stream = stream
        self.enabled = enabled
        self.done = 0
        self.computed = 0
        self.cached = 0
        self._t0 = time.monotonic()
        self._lock = threading.Lock()

    def eta_s(self) -> float | None:
        if self.computed == 0:
            return None
        rate = (time.monotonic() - self._t0) / self.computed
        return rate * (self.total - self.done)

    def update(self, what: str, *, cached: bool = False) -> str:
        with self._lock:
            self.done += 1
            if cached:
                self.cached += 1
            else:
                self.computed += 1
            pct = 100.0 * self.done / self.total if self.total else 100.0
            width = len(str(self.total))
            line = (f"{self.label}[{self.done:{width}d}/{self.total} {pct:3.0f}%] {what}"
                    f"{' (cached)' if cached else ''} | elapsed {format_duration(time.monotonic() - self._t0)}"
                    f" ETA {format_duration(self.eta_s()) if self.done < self.total else '0s'}")
            if self.enabled:
                print(line, file=self.stream or sys.stderr, flush=True)
            return line

    def note(self, text: str) -> None:
        if self.enabled:
            print(f"{self.label}{text}", file=self.stream or sys.stderr, flush=True)


# ------------------------------------------------------------------------------------ configurations

_SPEC_KEYS = ("name", "provider", "model", "temperature", "base_url", "api_version", "deployment",
              "max_tokens", "timeout_s", "max_retries", "tool_mode", "api_key_env")
_CONNECTION_VARS = ("BASE_URL", "MODEL", "API_KEY", "API_VERSION", "DEPLOYMENT", "SCRIPT")


@dataclass(frozen=True)
class ModelConfig:
    """One benchmark configuration: a name plus ``TAPAS_LLM_*`` settings.

    ``settings`` holds the given keys (those of :data:`tapas_mcp.llm.config.ENV_FIELDS`);
    ``api_key_env`` names the environment variable that holds the key (default: the inherited
    ``TAPAS_LLM_API_KEY``). :meth:`env` is the environment the LLM layer sees for this
    configuration; :meth:`fingerprint` identifies it in records (never includes a key).
    """

    name: str
    settings: dict[str, str] = field(default_factory=dict)
    api_key_env: str | None = None
    scripted: bool = False

    def env(self, base: Mapping[str, str] | None = None) -> dict[str, str]:
        env = dict(os.environ if base is None else base)
        new_provider = self.settings.get("provider")
        if new_provider and new_provider != env.get("TAPAS_LLM_PROVIDER", "").strip().lower():
            for var in _CONNECTION_VARS:  # another provider: the inherited endpoint/model/key do not apply
                env.pop(f"TAPAS_LLM_{var}", None)
        for k, v in self.settings.items():
            env[f"TAPAS_LLM_{ENV_FIELDS[k]}"] = str(v)
        if self.api_key_env:
            key = env.get(self.api_key_env)
            if not key:
                raise BenchError(f"configuration {self.name!r}: environment variable {self.api_key_env} "
                                 "(api_key_env) is not set")
            env["TAPAS_LLM_API_KEY"] = key
        return env

    def describe(self, base: Mapping[str, str] | None = None) -> dict[str, Any]:
        """provider, model, temperature, base URL as the LLM layer resolves them (no key)."""
        if self.scripted:
            return {"provider": "scripted", "model": "scripted", "temperature": None}
        try:
            d = load_llm_config(self.env(base)).describe()
        except TapasError as exc:
            raise BenchError(f"configuration {self.name!r}: {exc.message}", hint=exc.hint) from None
        return {k: d.get(k) for k in ("provider", "model", "base_url", "temperature", "tool_mode")}

    def fingerprint(self, base: Mapping[str, str] | None = None, extra: Mapping[str, Any] | None = None) -> str:
        blob = json.dumps({"describe": self.describe(base), "extra": dict(extra or {})}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def parse_model_spec(spec: str) -> ModelConfig:
    """``name=gpt4o,provider=azure,model=gpt-4o,temperature=0`` -> :class:`ModelConfig`.

    Keys: name (required unless model is given), provider, model, temperature, base_url,
    api_version, deployment, max_tokens, timeout_s, max_retries, tool_mode, api_key_env. An API
    key is never accepted on the command line (it would end up in shell history and records).
    """
    items: dict[str, str] = {}
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        if "=" not in part:
            raise BenchError(f"--model {spec!r}: {part!r} is not key=value",
                             hint="e.g. --model name=gpt4o,provider=openai,model=gpt-4o,temperature=0")
        k, v = (x.strip() for x in part.split("=", 1))
        k = k.lower().replace("-", "_")
        if k in ("api_key", "key"):
            raise BenchError("--model: an API key is not accepted on the command line",
                             hint="export TAPAS_LLM_API_KEY, or name another variable with api_key_env=VAR")
        if k not in _SPEC_KEYS:
            raise BenchError(f"--model {spec!r}: unknown key {k!r}", hint="keys: " + ", ".join(_SPEC_KEYS))
        if k in items:
            raise BenchError(f"--model {spec!r}: {k!r} given twice")
        items[k] = v
    name = items.pop("name", None) or items.get("model")
    if not name:
        raise BenchError(f"--model {spec!r}: give name= (or at least model=)")
    if "temperature" in items:
        try:
            float(items["temperature"])
        except ValueError:
            raise BenchError(f"--model {spec!r}: temperature {items['temperature']!r} is not a number") from None
    if "provider" in items:
        items["provider"] = items["provider"].lower()
    key_env = items.pop("api_key_env", None)
    return ModelConfig(name=name, settings=items, api_key_env=key_env)


def expand_configs(configs: list[ModelConfig], temperatures: list[float] | None) -> list[ModelConfig]:
    """Each configuration at each temperature (names get ``@t<temperature>`` when several)."""
    if not temperatures:
        return list(configs)
    out = []
    for c in configs:
        for t in temperatures:
            name = c.name if len(temperatures) == 1 else f"{c.name}@t{t:g}"
            out.append(ModelConfig(name=name, settings={**c.settings, "temperature": f"{t:g}"},
                                   api_key_env=c.api_key_env, scripted=c.scripted))
    names = [c.name for c in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BenchError(f"configuration names repeat: {', '.join(dup)}", hint="give each --model a distinct name=")
    return out


def parse_int_list(text: str, *, lo: int = 1, hi: int | None = None, what: str = "value") -> list[int]:
    """``1-5,7`` -> [1, 2, 3, 4, 5, 7] (sorted, unique, within [lo, hi])."""
    out: set[int] = set()
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)|(\d+)", part)
        if not m:
            raise BenchError(f"{what} list {text!r}: {part!r} is not N or N-M")
        a, b = (int(m.group(1)), int(m.group(2))) if m.group(1) else (int(m.group(3)), int(m.group(3)))
        if a > b:
            raise BenchError(f"{what} list {text!r}: range {part!r} runs backwards")
        for n in range(a, b + 1):
            if n < lo or (hi is not None and n > hi):
                raise BenchError(f"{what} {n} is out of range [{lo}, {hi if hi is not None else '...'}]")
            out.add(n)
    if not out:
        raise BenchError(f"{what} list {text!r} is empty")
    return sorted(out)


def parse_float_list(text: str, *, what: str = "value", lo: float = 0.0, hi: float = 2.0) -> list[float]:
    out = []
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        try:
            v = float(part)
        except ValueError:
            raise BenchError(f"{what} {part!r} is not a number") from None
        if not lo <= v <= hi:
            raise BenchError(f"{what} {v:g} is out of range [{lo:g}, {hi:g}]")
        if v not in out:
            out.append(v)
    if not out:
        raise BenchError(f"{what} list {text!r} is empty")
    return out


# ------------------------------------------------------------------------------------ scripted LLM


class ScriptBook:
    """Scripted-LLM replies keyed by task path and agent (a JSON object), for smoke runs.

    Format::

        {"*":          {"critic": "{\\"score\\": 1.0, \\"feedback\\": \\"ok\\"}"},
         "blocksworld": {"domain_generator": "```python ...```",
                         "p01": {"initial_state_generator": ["first reply", "second reply"],
                                 "goal_generator": {"raise": "llm_unavailable", "message": "down"}}}}

    :meth:`reply` looks up ``agent`` at the most specific path first (``blocksworld/p01``, then
    ``blocksworld``, then ``*``). A string or ``{"text", "tool_calls"}`` object answers every call;
    a list answers the calls of one task in order (running out raises ``llm_script_exhausted``);
    ``{"raise": code, "message": ...}`` raises that LLM error (``llm_unavailable``,
    ``llm_bad_response``, ``llm_auth``, ``llm_timeout``).
    """

    def __init__(self, data: Any, *, source: str = "script") -> None:
        if not isinstance(data, dict):
            raise BenchError(f"{source}: a bench script is a JSON object "
                             '{"<task>": {"<agent>": reply | [replies], "<subtask>": {...}}, "*": {...}}')
        self.data = data
        self.source = source
        self._counters: dict[tuple[str, ...], int] = {}
        self._lock = threading.Lock()

    @classmethod
    def load(cls, path: str | Path) -> ScriptBook:
        return cls(read_json(path), source=str(path))

    def _find(self, path: tuple[str, ...], agent: str) -> tuple[tuple[str, ...], Any] | None:
        for depth in range(len(path), -1, -1):
            node: Any = self.data
            for k in path[:depth]:
                node = node.get(k) if isinstance(node, dict) else None
            if isinstance(node, dict) and agent in node:
                return path[:depth], node[agent]
        star = self.data.get("*")
        if isinstance(star, dict) and agent in star:
            return ("*",), star[agent]
        return None

    def reply(self, path: tuple[str, ...], agent: str, instance: str = "") -> Any:
        """The next reply for ``agent`` working on ``path`` (``instance`` separates repeated runs
        of the same task, e.g. the workspace id, so each run starts at the list's beginning)."""
        found = self._find(path, agent)
        if found is None:
            raise LLMScriptExhausted(f"{self.source}: no scripted reply for agent {agent!r} at {'/'.join(path)}",
                                     hint="add it to the bench script")
        where, value = found
        if isinstance(value, list):
            key = (instance, *path, agent)
            with self._lock:
                i = self._counters.get(key, 0)
                self._counters[key] = i + 1
            if i >= len(value):
                raise LLMScriptExhausted(f"{self.source}: the {len(value)} scripted replies for {agent!r} at "
                                         f"{'/'.join(where)} are used up", hint="add replies to the bench script")
            value = value[i]
        if isinstance(value, dict) and "raise" in value:
            cls = {"llm_unavailable": LLMUnavailable, "llm_bad_response": LLMBadResponse, "llm_auth": LLMAuthError,
                   "llm_timeout": LLMTimeout}.get(str(value["raise"]), LLMUnavailable)
            raise cls(str(value.get("message") or f"scripted {value['raise']}"))
        if not isinstance(value, (str, dict)):
            raise BenchError(f"{self.source}: reply for {agent!r} at {'/'.join(where)} must be a string or an object")
        return value


# ------------------------------------------------------------------------------------ runtime, usage


def bench_settings() -> Settings:
    """The settings a benchmark's command line reads (e.g. ``llmp_data``, the LLM configuration), as
    :func:`open_runtime` loads a runtime's: the harness's composition root. A bad setting is a
    :class:`BenchError`."""
    try:
        return load_settings()
    except TapasError as exc:
        raise BenchError(exc.message, hint=exc.hint) from None


@contextlib.contextmanager
def open_runtime(home: str | Path, **overrides: Any) -> Iterator[Any]:
    """A :class:`tapas_mcp.ops.runtime.Runtime` with its data under ``home`` (closed at the end)."""
    settings = load_settings(home=str(home), **overrides)
    rt = Runtime.open(settings)
    try:
        yield rt
    finally:
        rt.close()


def usage_totals(usages: list[Mapping[str, Any] | None]) -> dict[str, Any]:
    """Sum of UsageSnapshot-shaped dicts: calls, errors, input/output/total tokens, estimated."""
    tot = {"calls": 0, "errors": 0, "input_tokens": 0, "output_tokens": 0, "total_tokens": 0, "estimated": False}
    for u in usages:
        if not u:
            continue
        for k in ("calls", "errors", "input_tokens", "output_tokens"):
            tot[k] += int(u.get(k) or 0)
        tot["estimated"] = bool(tot["estimated"] or u.get("estimated"))
    tot["total_tokens"] = tot["input_tokens"] + tot["output_tokens"]
    return tot


def machine_info() -> dict[str, Any]:
    """Hardware and versions to print beside figures."""
    info: dict[str, Any] = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break

    for dist in ("tapas-mcp", "unified-planning", "up-fast-downward", "up-enhsp", "mcp"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            info[dist] = metadata.version(dist)
    return info


# ------------------------------------------------------------------------------------ formulation facts (issue 14)

INTENT_VERDICTS = ("satisfied", "revised", "violated", "not_run")
#: the agent whose calls the "without the check" figures leave out
INTENT_AGENT = "intent_checker"


def formulation_fields(stages: list[Mapping[str, Any]]) -> dict[str, Any]:
    """``assumptions`` (every generation's ``stages[].assumptions``, repeats dropped) and
    ``memories`` (``stages[].memory_verdicts`` split into applied and declined, with the reason)."""
    assumptions: list[dict[str, Any]] = []
    seen: set[tuple] = set()
    memories: dict[str, list[dict[str, Any]]] = {"applied": [], "declined": []}
    for st in stages:
        for a in st.get("assumptions") or []:
            key = (a.get("part"), a.get("what"), tuple(a.get("objects") or []))
            if key not in seen:
                seen.add(key)
                assumptions.append({k: a.get(k) for k in ("part", "what", "objects", "kind", "agent")})
        for m in st.get("memory_verdicts") or []:
            memories["applied" if m.get("applied") else "declined"].append(
                {"summary": m.get("summary"), "score": m.get("score"), "reason": m.get("reason"),
                 "stage": st.get("stage")})
    return {"assumptions": assumptions[:50], "memories": {k: v[:20] for k, v in memories.items()}}


def intent_fields(check: Any, why: str | None = None) -> dict[str, Any]:
    """A record's ``intent_check``: verdict, rounds, revisions, the requirements still violated, the
    note and, per round, the score, the violated requirements, the flawed steps the checker named
    and the side effects it found unsettled; ``check`` None -> verdict ``not_run`` with ``why``."""
    if check is None:
        return {"verdict": "not_run", "rounds": 0, "revisions": 0, "violated": [], "note": why, "scores": []}
    d = check.model_dump(mode="json") if hasattr(check, "model_dump") else dict(check)
    return {"verdict": d.get("verdict"), "rounds": d.get("rounds", 0), "revisions": d.get("revisions", 0),
            "violated": list(d.get("violated") or [])[:20], "note": d.get("note"),
            "scores": [h.get("score") for h in d.get("history") or []],
            "violated_by_round": [list(h.get("violated") or [])[:10] for h in d.get("history") or []],
            "steps_by_round": [list(h.get("steps") or [])[:10] for h in d.get("history") or []],
            "unsettled_by_round": [list(h.get("unsettled") or [])[:10] for h in d.get("history") or []]}


def by_agent(usages: list[Mapping[str, Any] | None]) -> dict[str, dict[str, int]]:
    """LLM calls and tokens per agent, summed over UsageSnapshot-shaped dicts."""
    out: dict[str, dict[str, int]] = {}
    for u in usages:
        for agent, a in ((u or {}).get("agents") or {}).items():
            d = out.setdefault(agent, {"calls": 0, "tokens": 0})
            d["calls"] += int(a.get("calls") or 0)
            d["tokens"] += int(a.get("input_tokens") or 0) + int(a.get("output_tokens") or 0)
    return out


def without_check(calls: int, tokens: int, agents: Mapping[str, Mapping[str, int]],
                  check_cost: Mapping[str, int] | None = None) -> dict[str, Any]:
    """LLM calls and tokens of a record without the plan-intent check: ``check_cost`` (everything
    the check's own call made: the checker and the goal revisions it caused) when known, else the
    ``intent_checker`` agent's calls only; ``excludes`` says which."""
    if check_cost is not None:
        return {"llm_calls": calls - int(check_cost.get("calls") or 0),
                "tokens": tokens - int(check_cost.get("tokens") or 0),
                "excludes": "intent_checker calls and the goal revisions they caused"}
    mine = agents.get(INTENT_AGENT) or {}
    return {"llm_calls": calls - int(mine.get("calls") or 0), "tokens": tokens - int(mine.get("tokens") or 0),
            "excludes": "intent_checker calls only"}


def fmt_num(v: float | None) -> str:
    """A figure for a table: ``–`` for none, whole numbers without decimals, else one decimal."""
    return "–" if v is None else f"{v:.0f}" if abs(v - round(v)) < 0.05 else f"{v:.1f}"


def median(values: list[float | None]) -> float | None:
    """The median of the values that are not None (None when there are none)."""
    vals = [v for v in values if v is not None]
    return float(statistics.median(vals)) if vals else None


def formulation_counts(records: list[Mapping[str, Any]]) -> dict[str, Any]:
    """Per group of problem records: how many list assumptions, the intent verdicts, the memories
    applied and declined, and the median LLM calls and tokens with and without the check."""
    verdicts = dict.fromkeys(INTENT_VERDICTS, 0)
    for r in records:
        v = (r.get("intent_check") or {}).get("verdict") or "not_run"
        verdicts[v if v in verdicts else "not_run"] += 1
    no_check = [r.get("without_check") or {} for r in records]
    excludes = sorted({w.get("excludes") for w in no_check if w.get("excludes")})
    return {
        "problems": len(records),
        "with_assumptions": sum(1 for r in records if r.get("assumptions")),
        "assumptions": sum(len(r.get("assumptions") or []) for r in records),
        "intent": verdicts,
        "memories_applied": sum(len((r.get("memories") or {}).get("applied") or []) for r in records),
        "memories_declined": sum(len((r.get("memories") or {}).get("declined") or []) for r in records),
        "median_llm_calls": median([r.get("llm_calls") or 0 for r in records]),
        "median_tokens": median([r.get("tokens") or 0 for r in records]),
        "median_llm_calls_without_check": median([w.get("llm_calls") for w in no_check if "llm_calls" in w]),
        "median_tokens_without_check": median([w.get("tokens") for w in no_check if "tokens" in w]),
        "without_check_excludes": "; ".join(excludes) or None,
    }
