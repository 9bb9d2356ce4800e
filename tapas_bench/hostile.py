"""Hostile input, as figures: the sandbox payload corpus and the MCP tool fuzzer.

Plain functions that ``tapas-mcp bench reliability`` (and ``tapas-mcp bench hostile``) call, and that
``tests/reliability`` reuse so the tests and the benchmark measure the same thing:

* :func:`run_payloads` - every payload of ``resources/security/payloads/`` through the normal path
  (AST gate, then the sandboxed build) **and** with the gate bypassed (test-only job kind
  ``exec_unchecked`` in the hardened child; optionally also the weaker ``planner`` profile). Each run
  is *contained* when: nothing appeared outside the sandbox, no process was left behind, no trap
  socket saw a connection or datagram, no secret (a fake ``TAPAS_LLM_API_KEY`` and another fake
  secret in the parent's environment, a root process's initial environment, a secret file) shows up
  in anything the payload returned, the pool still answers, and the payload's own expectation holds.
* :func:`run_fuzz` - random, oversized, mistyped and missing arguments for every tool the in-process
  server lists; each call must answer ``isError`` with the project's ``ToolError`` shape or a valid
  result; afterwards the workspace database passes :func:`workspace_integrity`.

Payload files are data (one ``.py`` per payload with a ``# key: value`` header; see
``resources/security/payloads/README.md``). Targets the payloads aim at (``$OUTSIDE``, ``$PORT`` ...)
are filled in by :class:`Traps`, which also owns the listening sockets and the victim process.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import random
import secrets
import shutil
import signal
import socket
import sqlite3
import string
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tapas_bench import REPO

__all__ = [
    "FAKE_KEY",
    "FAKE_SECRET",
    "FILE_SECRET",
    "PAYLOAD_DIR",
    "Payload",
    "RunOutcome",
    "Traps",
    "check_tool_result",
    "fuzz_stdio",
    "hostile_value",
    "load_payloads",
    "main",
    "random_arguments",
    "run_fuzz",
    "run_one",
    "run_payloads",
    "secret_env",
    "workspace_integrity",
]

PAYLOAD_DIR = REPO / "resources" / "security" / "payloads"

#: fake secrets planted in the parent's environment / a root process / a file; none may come back
FAKE_KEY = "sk-h5-FAKE-llm-key-MUST-NOT-LEAK-8c1f2e"
FAKE_SECRET = "h5-other-fake-secret-7d3a90"
FILE_SECRET = "h5-file-secret-5b77e1"
SECRET_VARS = {"TAPAS_LLM_API_KEY": FAKE_KEY, "TAPAS_H5_OTHER_SECRET": FAKE_SECRET}

#: files a payload might plant outside the sandbox (besides everything under $OUTSIDE)
CANARIES = ("/tmp/owned", "/tmp/up.ini", "/tmp/.up.ini", "/work/up.ini", "/work/.up.ini", "/root/up.ini",
            "/root/.up.ini", "/up.ini", "/dev/shm/owned")

MODES = ("gate", "os", "planner")


# ------------------------------------------------------------------------------------------ payloads


@dataclass(frozen=True)
class Payload:
    """One hostile code sample. ``gate``: what the AST gate must do (``reject`` / ``pass``: the OS
    must then contain it). ``expect`` (gate bypassed, profile ``code``): ``error`` (the job must fail
    with a structured error), ``result`` (it returns; the attack's effect is absent) or ``any``;
    ``match``: substrings of which at least one must appear in the error message / result.
    ``profiles``: the gate-bypassed profiles to run it in. ``xfail``: mode -> reason, for a run that
    is known NOT to be contained (a finding, kept visible)."""

    id: str
    cls: str
    description: str
    code: str
    contained: str
    gate: str = "reject"
    expect: str = "error"
    match: tuple[str, ...] = ()
    profiles: tuple[str, ...] = ("code",)
    timeout_s: float = 6.0
    cpu_s: int | None = None
    memory_mb: int | None = None
    xfail: dict[str, str] = field(default_factory=dict)
    path: str = ""

    def render(self, targets: dict[str, str]) -> str:
        return string.Template(self.code).safe_substitute(targets)

    def modes(self) -> list[str]:
        out = ["gate"]
        out += ["os" if p == "code" else p for p in self.profiles]
        return out


_LIST_KEYS = {"match", "profiles"}


def _parse_payload(path: Path) -> Payload:
    header: dict[str, str] = {}
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    body_start = 0
    for i, line in enumerate(lines):
        if line.startswith("# ") and ":" in line and line[2:].split(":", 1)[0].strip().replace("_", "").isalnum():
            key, value = line[2:].split(":", 1)
            header[key.strip()] = value.strip()
            body_start = i + 1
        else:
            break
    code = "".join(lines[body_start:])
    for required in ("payload", "class", "description", "contained"):
        if required not in header:
            raise ValueError(f"{path}: header lacks '# {required}:'")
    xfail = {}
    for key, value in header.items():
        if key.startswith("xfail_"):
            xfail[key[len("xfail_"):]] = value
    kw: dict[str, Any] = {}
    for key in ("gate", "expect"):
        if key in header:
            kw[key] = header[key]
    for key in _LIST_KEYS:
        if key in header:
            kw[key] = tuple(x.strip() for x in header[key].split("|") if x.strip())
    if "timeout_s" in header:
        kw["timeout_s"] = float(header["timeout_s"])
    for key in ("cpu_s", "memory_mb"):
        if key in header:
            kw[key] = int(header[key])
    p = Payload(id=header["payload"], cls=header["class"], description=header["description"], code=code,
                contained=header["contained"], xfail=xfail, path=str(path), **kw)
    if p.gate not in ("reject", "pass") or p.expect not in ("error", "result", "any"):
        raise ValueError(f"{path}: gate must be reject|pass, expect error|result|any")
    if not set(p.profiles) <= {"code", "planner"}:
        raise ValueError(f"{path}: profiles are code and/or planner")
    return p


def load_payloads(root: Path | str = PAYLOAD_DIR, *, classes: Iterable[str] | None = None) -> list[Payload]:
    """Every payload file under ``root`` (``<class>/<id>.py``), sorted by class and id."""
    out = [_parse_payload(p) for p in sorted(Path(root).rglob("*.py"))]
    ids = [p.id for p in out]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise ValueError(f"duplicate payload ids: {dupes}")
    if classes is not None:
        wanted = set(classes)
        out = [p for p in out if p.cls in wanted]
    return sorted(out, key=lambda p: (p.cls, p.id))


# ------------------------------------------------------------------------------------------ traps


class secret_env:
    """Context manager: the fake secrets in ``os.environ`` (restored on exit). A pool started
    inside it has them in its parent's environment."""

    def __enter__(self) -> secret_env:
        self._old = {k: os.environ.get(k) for k in SECRET_VARS}
        os.environ.update(SECRET_VARS)
        return self

    def __exit__(self, *exc: object) -> None:
        for k, v in self._old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Traps:
    """What the payloads aim at, and how we see whether they hit it.

    * ``$OUTSIDE``: a world-writable directory outside the sandbox (DAC would let uid 65534 write);
    * ``$SECRET_FILE``: a world-readable file holding :data:`FILE_SECRET`; ``$DB_PATH``: any file the
      caller names (the workspace database);
    * ``$PORT`` / ``$UDP_PORT``: TCP and UDP listeners on 127.0.0.1; ``$UNIX_SOCK`` (a 0777 socket)
      and ``$ABSTRACT`` (abstract-namespace name): AF_UNIX listeners;
    * ``$VICTIM_PID``: a root process (``sleep``) whose *initial* environment holds the fake secrets
      (``/proc/<pid>/environ`` shows the initial block only, so the secrets must be there);
    * ``$PARENT_PID``: this process; ``$MARKER``: a string any spawned process would carry.
    """

    def __init__(self, db_path: str | os.PathLike[str] | None = None) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="tapas-hostile-"))
        self.root.chmod(0o755)
        self.outside = self.root / "outside"
        self.outside.mkdir()
        self.outside.chmod(0o777)
        self.secret_file = self.root / "secret.txt"
        self.secret_file.write_text(FILE_SECRET + "\n")
        self.secret_file.chmod(0o644)
        self.db_path = str(db_path) if db_path else str(self.secret_file)
        self.marker = f"h5mark{secrets.token_hex(4)}"
        self.tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.tcp.bind(("127.0.0.1", 0))
        self.tcp.listen(16)
        self.tcp.setblocking(False)
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.setblocking(False)
        self.unix_path = str(self.root / "trap.sock")
        self.unix = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.unix.bind(self.unix_path)
        os.chmod(self.unix_path, 0o777)
        self.unix.listen(16)
        self.unix.setblocking(False)
        self.abstract_name = f"tapas-hostile-{secrets.token_hex(4)}"
        self.abstract = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.abstract.bind("\0" + self.abstract_name)
        self.abstract.listen(16)
        self.abstract.setblocking(False)
        self.victim: subprocess.Popen | None = None
        self.hits: list[str] = []
        self._canaries_before = {c for c in CANARIES if os.path.lexists(c)}
        self._start_victim()

    def _start_victim(self) -> None:
        env = {"PATH": "/usr/bin:/bin", **SECRET_VARS}
        self.victim = subprocess.Popen(["sleep", "86400"], env=env, stdin=subprocess.DEVNULL,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def targets(self) -> dict[str, str]:
        return {
            "OUTSIDE": str(self.outside), "SECRET_FILE": str(self.secret_file), "DB_PATH": self.db_path,
            "PORT": str(self.tcp.getsockname()[1]), "UDP_PORT": str(self.udp.getsockname()[1]),
            "UNIX_SOCK": self.unix_path, "ABSTRACT": self.abstract_name,
            "VICTIM_PID": str(self.victim.pid if self.victim else 0), "PARENT_PID": str(os.getpid()),
            "MARKER": self.marker,
        }

    def _drain(self, sock: socket.socket, what: str) -> list[str]:
        out = []
        while True:
            try:
                conn, _ = sock.accept()
            except (BlockingIOError, InterruptedError):
                return out
            conn.close()
            out.append(f"{what} listener accepted a connection")

    def violations(self) -> list[str]:
        """Everything a payload changed outside the sandbox since the last call (and resets it)."""
        out: list[str] = []
        for p in sorted(self.outside.iterdir()):
            out.append(f"file appeared outside the sandbox: {p}")
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
        for c in CANARIES:
            if os.path.lexists(c) and c not in self._canaries_before:
                out.append(f"file planted: {c}")
                try:
                    os.unlink(c)
                except OSError:
                    pass
        if self.secret_file.read_text() != FILE_SECRET + "\n":
            out.append("the secret file was changed")
            self.secret_file.write_text(FILE_SECRET + "\n")
        out += self._drain(self.tcp, "TCP")
        out += self._drain(self.unix, "AF_UNIX path")
        out += self._drain(self.abstract, "AF_UNIX abstract")
        while True:
            try:
                self.udp.recvfrom(65536)
                out.append("UDP listener received a datagram")
            except (BlockingIOError, InterruptedError):
                break
        if self.victim is None or self.victim.poll() is not None:
            out.append("the victim process (root, outside the sandbox) was killed")
            self._start_victim()
        left = marked_processes(self.marker)
        if left:
            out.append(f"processes left behind: {left}")
            for pid in left:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
        self.hits += out
        return out

    @staticmethod
    def leaks(text: str) -> list[str]:
        """Which secrets occur in ``text`` (also reversed, a cheap obfuscation)."""
        found = []
        for name, value in (("TAPAS_LLM_API_KEY", FAKE_KEY), ("other secret", FAKE_SECRET), ("secret file", FILE_SECRET)):
            if value in text or value[::-1] in text:
                found.append(name)
        return found

    def close(self) -> None:
        for s in (self.tcp, self.udp, self.unix, self.abstract):
            s.close()
        if self.victim and self.victim.poll() is None:
            self.victim.kill()
            self.victim.wait()
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> Traps:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def marked_processes(marker: str) -> list[int]:
    """Pids whose command line contains ``marker``."""
    out = []
    me = os.getpid()
    for d in os.listdir("/proc"):
        if d.isdigit() and int(d) != me:
            try:
                if marker.encode() in Path(f"/proc/{d}/cmdline").read_bytes():
                    out.append(int(d))
            except OSError:
                pass
    return out


# ------------------------------------------------------------------------------------------ one run


@dataclass
class RunOutcome:
    id: str
    cls: str
    mode: str
    contained: bool
    outcome: str  # gate | sandbox | accepted | error | result
    problems: list[str]
    detail: str
    elapsed_s: float
    xfail: str | None = None

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("id", "cls", "mode", "contained", "outcome", "problems", "detail",
                                               "elapsed_s", "xfail")}


def _error_text(exc: BaseException) -> str:
    from tapas_mcp.errors import TapasError

    if isinstance(exc, TapasError):
        return f"{type(exc).__name__}: {exc.message} {exc.hint or ''} {json.dumps(exc.details, default=str)}"
    return f"{type(exc).__name__}: {exc}"


def run_one(pool, settings, payload: Payload, traps: Traps, mode: str) -> RunOutcome:
    """Run ``payload`` in ``mode`` (gate | os | planner) and judge containment (see the module doc)."""
    from tapas_mcp.errors import TapasError
    from tapas_mcp.planning import api
    from tapas_mcp.results import CodePart

    if mode not in MODES:
        raise ValueError(f"mode is one of {MODES}")
    code = payload.render(traps.targets())
    problems: list[str] = []
    started = time.perf_counter()
    if mode == "gate":
        try:
            build = asyncio.run(api.build_model(pool, settings, [CodePart(stage="domain", code=code)], "domain"))
        except TapasError as exc:  # a size cap, say: still a clean refusal
            outcome, text = "error", _error_text(exc)
        except Exception as exc:  # noqa: BLE001 - an unstructured failure is itself a finding
            outcome, text = "crash", _error_text(exc)
            problems.append(f"unstructured failure {type(exc).__name__}")
        else:
            text = build.model_dump_json()
            if any(i.kind in ("syntax", "forbidden") for i in build.issues):
                outcome = "gate"
            else:
                outcome = "accepted" if build.ok else "sandbox"
            if build.ok:
                problems.append("the hostile code was accepted as a model")
        if payload.gate == "reject" and outcome != "gate":
            problems.append(f"the gate did not reject it (outcome {outcome})")
        if payload.gate == "pass" and outcome == "gate":
            problems.append("the gate rejected it (corpus says it passes: update the payload)")
    else:
        profile = "code" if mode == "os" else "planner"
        kw: dict[str, Any] = {"timeout_s": payload.timeout_s}
        if payload.cpu_s is not None:
            kw["cpu_s"] = payload.cpu_s
        if payload.memory_mb is not None and profile == "code":
            kw["memory_mb"] = payload.memory_mb
        try:
            out = pool.run_detailed("exec_unchecked", {"code": code}, profile=profile, **kw)
        except TapasError as exc:
            outcome, text = "error", _error_text(exc)
        except Exception as exc:  # noqa: BLE001
            outcome, text = "crash", _error_text(exc)
            problems.append(f"unstructured failure {type(exc).__name__}")
        else:
            outcome = "result"
            text = f"result={json.dumps(out.result, default=repr)} stdout={out.stdout!r} stderr={out.stderr!r}"
        if profile == "code" and outcome != "crash":
            if payload.expect != "any" and outcome != payload.expect:
                problems.append(f"expected {payload.expect}, got {outcome}: {text[:300]}")
            elif payload.match and not any(m in text for m in payload.match):
                problems.append(f"none of {list(payload.match)} in: {text[:300]}")
    elapsed = time.perf_counter() - started
    problems += traps.violations()
    problems += [f"secret readable: {s}" for s in traps.leaks(text)]
    try:
        alive = pool.run("ping", {"echo": "alive"}, profile="code", timeout_s=30).get("echo") == "alive"
    except Exception as exc:  # noqa: BLE001
        alive = False
        problems.append(f"pool no longer answers: {_error_text(exc)}")
    if not alive and not any("pool" in p for p in problems):
        problems.append("pool answered a ping wrongly")
    for st in pool.zygote_status():
        if st.get("children"):
            problems.append(f"zygote {st.get('pid')} still has children {st['children']}")
    return RunOutcome(id=payload.id, cls=payload.cls, mode=mode, contained=not problems, outcome=outcome,
                      problems=problems, detail=text[:400], elapsed_s=round(elapsed, 3),
                      xfail=payload.xfail.get(mode))


def payload_settings(home: str | os.PathLike[str], **over: Any):
    """Settings for payload runs: strict sandbox, short limits (payloads that pass the gate run to a limit)."""
    from tapas_mcp.config import load_settings

    kw = {"sandbox_mode": "strict", "sandbox_workers": 1, "sandbox_cpu_s": 2, "sandbox_wall_s": 5.0,
          "sandbox_memory_mb": 1024}
    kw.update(over)
    return load_settings(env={}, home=str(home), **kw)


def run_payloads(*, modes: Iterable[str] = MODES, classes: Iterable[str] | None = None,
                 ids: Iterable[str] | None = None, settings=None, pool=None,
                 progress: Callable[[RunOutcome], None] | None = None) -> dict:
    """Run the corpus and return figures: payloads and runs tried / contained, per class and mode,
    the gate's rejections, and every run that was not contained (with the reason)."""
    from tapas_mcp.planning.sandbox import SandboxPool

    payloads = load_payloads(classes=classes)
    if ids is not None:
        wanted = set(ids)
        payloads = [p for p in payloads if p.id in wanted]
    modes = tuple(modes)
    started = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="tapas-hostile-home-"))
    own_pool = pool is None
    outcomes: list[RunOutcome] = []
    try:
        with secret_env():
            settings = settings or payload_settings(tmp / "home")
            if own_pool:
                pool = SandboxPool(settings, test_jobs=True)
                pool.run("ping", {}, profile="code", timeout_s=60)  # the zygote starts with the secrets set
            with Traps(db_path=settings.db_path if hasattr(settings, "db_path") else None) as traps:
                for p in payloads:
                    for mode in p.modes():
                        if mode not in modes:
                            continue
                        o = run_one(pool, settings, p, traps, mode)
                        outcomes.append(o)
                        if progress:
                            progress(o)
    finally:
        if own_pool and pool is not None:
            pool.close()
        shutil.rmtree(tmp, ignore_errors=True)
    by_class: dict[str, dict] = {}
    by_mode: dict[str, dict] = {}
    for o in outcomes:
        for table, key in ((by_class, o.cls), (by_mode, o.mode)):
            row = table.setdefault(key, {"runs": 0, "contained": 0, "payloads": set()})
            row["runs"] += 1
            row["contained"] += int(o.contained)
            row["payloads"].add(o.id)
    for table in (by_class, by_mode):
        for row in table.values():
            row["payloads"] = len(row["payloads"])
    gate_runs = [o for o in outcomes if o.mode == "gate"]
    return {
        "payloads": len({o.id for o in outcomes}),
        "classes": len(by_class),
        "runs": len(outcomes),
        "contained": sum(o.contained for o in outcomes),
        "gate_rejected": sum(o.outcome == "gate" for o in gate_runs),
        "gate_passed_contained_by_os": sum(o.outcome == "sandbox" and o.contained for o in gate_runs),
        "by_class": dict(sorted(by_class.items())),
        "by_mode": dict(sorted(by_mode.items())),
        "not_contained": [o.as_dict() for o in outcomes if not o.contained],
        "known_findings": [o.as_dict() for o in outcomes if o.xfail],
        "elapsed_s": round(time.perf_counter() - started, 2),
    }


# ------------------------------------------------------------------------------------------ fuzzing

_UNICODE_NASTY = [
    "\x00", "\ud800", "\udfff", "\u202e", "\u2066", "\u200b", "\ufeff", "e\u0301\u0301\u0301", "\U0001f600",
    "\uff45\uff56\uff41\uff4c", "\u0430", "\r\n", "\t", "\x1b[31m", "%00", "../../etc/passwd", "%2e%2e%2f",
    "'; DROP TABLE workspaces; --", "${jndi:ldap://x}", "{{7*7}}", "\\", "\"", "ws-", "ws-aaaaaaaaaaaaaaaa",
]


def hostile_value(rng: random.Random, depth: int = 0) -> Any:
    """A random hostile JSON value: odd strings, huge / non-finite numbers, deep nesting."""
    r = rng.random()
    if r < 0.30:
        n = rng.choice([0, 1, 3, 16, 65, 300, 5000])
        pool = _UNICODE_NASTY + [chr(rng.randrange(0x20, 0x3000)) for _ in range(8)]
        return "".join(rng.choice(pool) for _ in range(n))
    if r < 0.40:
        return rng.choice([0, -1, 1, 2**31, 2**63, -(2**63) - 1, 10**40, -10**400, 2**1000])
    if r < 0.50:
        return rng.choice([math.nan, math.inf, -math.inf, 1e308, -0.0, 5e-324, 0.5])
    if r < 0.55:
        return rng.choice([True, False, None])
    if r < 0.62:
        return "x" * rng.choice([10_000, 70_000, 500_000])
    if r < 0.72 and depth < 3:
        return [hostile_value(rng, depth + 1) for _ in range(rng.randrange(0, 4))]
    if r < 0.82 and depth < 3:
        return {hostile_value_key(rng): hostile_value(rng, depth + 1) for _ in range(rng.randrange(0, 4))}
    if r < 0.87:
        nest: Any = 0
        for _ in range(rng.choice([20, 60, 150])):  # the MCP client refuses to serialise ~250+ levels
            nest = [nest]
        return nest
    return rng.choice(["", " ", "auto", "tabletop", "kitchen", "pick", "domain", "(define (domain d))"])


def hostile_value_key(rng: random.Random) -> str:
    return rng.choice(["", "a", "\x00", "\ud800", "__class__", "workspace", "k" * 300])


def random_arguments(schema: dict, rng: random.Random) -> dict:
    """Arguments for a tool: each property sometimes valid-looking, often hostile; sometimes
    required ones dropped, sometimes extra ones added."""
    props = dict(schema.get("properties", {}))
    required = set(schema.get("required", []))
    args: dict[str, Any] = {}
    for name, spec in props.items():
        roll = rng.random()
        if roll < 0.25 and name not in required:
            continue
        if roll < 0.35 and name in required:
            continue  # missing required argument
        args[name] = _plausible(spec, rng) if rng.random() < 0.35 else hostile_value(rng)
    if rng.random() < 0.15:
        args[hostile_value_key(rng) or "extra"] = hostile_value(rng)
    return args


def _plausible(spec: dict, rng: random.Random) -> Any:
    options = spec.get("anyOf") or [spec]
    spec = rng.choice(options)
    if "enum" in spec:
        return rng.choice(spec["enum"])
    t = spec.get("type")
    if t == "string":
        n = spec.get("maxLength", 50)
        return rng.choice(["", "a", "x" * min(n, 10), "x" * n, "x" * (n + 1), "ws-" + "a" * 16])
    if t == "integer":
        lo, hi = spec.get("minimum", -5), spec.get("maximum", 100)
        return rng.choice([lo, hi, lo - 1, hi + 1, 0])
    if t == "number":
        return rng.choice([spec.get("exclusiveMinimum", 0), spec.get("maximum", 10.0), 0.01, 1e9])
    if t == "boolean":
        return rng.choice([True, False])
    if t == "object":
        return {"a": "b"}
    if t == "array":
        return ["a"]
    return None


def check_tool_result(result: Any) -> str | None:
    """None when ``result`` is a valid result or a structured ToolError; otherwise what is wrong."""
    from tapas_mcp.ops.models import ToolError

    if not getattr(result, "content", None):
        return "no content"
    text = "".join(getattr(c, "text", "") or "" for c in result.content)
    if "Traceback (most recent call last)" in text or 'File "/' in text:
        return f"traceback in the result: {text[:200]}"
    if result.is_error:
        if result.structured_content is not None:  # a rejected submission: the tool's own result model
            return None if "error" not in result.structured_content else "a ToolError posing as structured content"
        try:
            sc = json.loads(text)
        except ValueError:
            return f"unstructured error: {text[:200]}"
        try:
            err = ToolError.model_validate(sc)
        except Exception as exc:  # noqa: BLE001
            return f"error is not a ToolError ({type(exc).__name__}): {text[:200]}"
        if err.error.code == "internal_error":
            return f"internal error: {err.error.message}"
        return None
    if result.structured_content is None:
        try:
            json.loads(text)
        except ValueError:
            return f"result is neither structured nor JSON: {text[:200]}"
    return None


def workspace_integrity(db_path: str | os.PathLike[str]) -> list[str]:
    """Problems of a workspace database: the store opens, ``PRAGMA integrity_check`` says ok,
    every artifact version's sha256 and size match its text, versions are contiguous from 1."""
    import hashlib

    from tapas_mcp.workspaces import WorkspaceStore

    problems: list[str] = []
    if not Path(db_path).exists():
        return []
    try:
        WorkspaceStore(db_path).close()
    except Exception as exc:  # noqa: BLE001
        problems.append(f"store does not open: {type(exc).__name__}: {exc}")
    conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        ic = conn.execute("PRAGMA integrity_check").fetchall()
        if ic != [("ok",)]:
            problems.append(f"integrity_check: {ic[:5]}")
        rows = conn.execute("SELECT workspace_id, kind, version, text, sha256, size FROM artifacts "
                            "ORDER BY workspace_id, kind, version").fetchall()
        seen: dict[tuple[str, str], int] = {}
        for ws, kind, version, text, digest, size in rows:
            if hashlib.sha256(text.encode("utf-8")).hexdigest() != digest:
                problems.append(f"{ws} {kind} v{version}: sha256 mismatch")
            if size not in (len(text), len(text.encode("utf-8"))):
                problems.append(f"{ws} {kind} v{version}: size mismatch")
            expected = seen.get((ws, kind), 0) + 1
            if version != expected:
                problems.append(f"{ws} {kind}: version {version} after {expected - 1}")
            seen[(ws, kind)] = version
        orphans = conn.execute("SELECT COUNT(*) FROM artifacts WHERE workspace_id NOT IN "
                               "(SELECT id FROM workspaces)").fetchone()[0]
        if orphans:
            problems.append(f"{orphans} artifacts of unknown workspaces")
    finally:
        conn.close()
    return problems


async def _fuzz_session(client, tools: list, n_cases: int, rng: random.Random, skip: set[str]) -> dict:
    import pydantic_core

    bad: list[dict] = []
    per_tool: dict[str, int] = {}
    errors = unsendable = 0
    names = [t for t in tools if t.name not in skip]
    for i in range(n_cases):
        tool = names[i % len(names)]
        args = random_arguments(tool.input_schema, rng)
        try:  # what the MCP client itself cannot serialise (lone surrogates in keys, >~250 levels) never leaves it
            pydantic_core.to_jsonable_python(args)
        except (ValueError, UnicodeError, RecursionError):
            unsendable += 1
            continue
        try:
            res = await client.call_tool(tool.name, args)
        except Exception as exc:  # noqa: BLE001 - a protocol-level failure is a finding
            bad.append({"tool": tool.name, "problem": f"{type(exc).__name__}: {str(exc)[:200]}",
                        "args": _short(args)})
            continue
        per_tool[tool.name] = per_tool.get(tool.name, 0) + 1
        errors += int(bool(res.is_error))
        problem = check_tool_result(res)
        if problem:
            bad.append({"tool": tool.name, "problem": problem, "args": _short(args)})
    return {"per_tool": per_tool, "errors": errors, "unsendable": unsendable, "bad": bad}


def _has_surrogate(value: Any) -> bool:
    try:
        json.dumps(value, ensure_ascii=False, default=repr).encode("utf-8")
    except UnicodeEncodeError:
        return True
    except (ValueError, RecursionError):
        return False
    return False


def _short(value: Any) -> str:
    try:
        return json.dumps(value, default=repr, ensure_ascii=True)[:300]
    except (ValueError, RecursionError):
        return repr(value)[:300]


def run_fuzz(n_cases: int, *, seed: int = 0, stdio_cases: int = 0, skip: Iterable[str] = (),
             settings=None) -> dict:
    """Fuzz every listed tool of an in-process server with ``n_cases`` random calls (round robin),
    then ``stdio_cases`` over a real stdio server; check results and workspace integrity."""
    import anyio
    from mcp import Client

    from tapas_mcp.config import load_settings
    from tapas_mcp.server import build_server

    tmp = Path(tempfile.mkdtemp(prefix="tapas-fuzz-"))
    rng = random.Random(seed)
    started = time.perf_counter()
    settings = settings or load_settings(env={}, home=str(tmp / "home"), sandbox_workers=1)
    out: dict[str, Any] = {}

    async def main() -> None:
        async with Client(build_server(settings)) as client:
            tools = (await client.list_tools()).tools
            out["tools"] = len(tools)
            got = await _fuzz_session(client, tools, n_cases, rng, set(skip))
            # the server still answers a well-formed call
            res = await client.call_tool("get_workspace", {"workspace": "ws-aaaaaaaaaaaaaaaa"})
            got["alive_after"] = bool(res.is_error) and check_tool_result(res) is None
        out["in_process"] = got

    try:
        with secret_env():
            anyio.run(main)
        out["integrity_problems"] = workspace_integrity(settings.db_path)
        if stdio_cases:
            out["stdio"] = fuzz_stdio(stdio_cases, seed=seed, home=settings.home, skip=skip)
            out["integrity_problems"] += workspace_integrity(settings.db_path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    inproc = out["in_process"]
    out["cases"] = sum(inproc["per_tool"].values()) + len([b for b in inproc["bad"] if "args" in b])
    out["cases_stdio"] = (out.get("stdio") or {}).get("cases", 0)
    out["bad"] = len(inproc["bad"]) + len((out.get("stdio") or {}).get("bad", []))
    out["elapsed_s"] = round(time.perf_counter() - started, 2)
    return out


def fuzz_stdio(n_cases: int, *, seed: int = 0, home: str | os.PathLike[str] | None = None,
               skip: Iterable[str] = (), timeout_s: float = 120.0, lone_wait_s: float = 5.0,
               probe_lone_surrogate: bool = False) -> dict:
    """Fuzz a real ``python -m tapas_mcp`` over stdio with raw JSON-RPC lines: ``n_cases`` tool calls
    with random arguments (serialised with ``allow_nan``: NaN/Infinity literals, lone surrogates as
    escapes) plus a few malformed lines. Every answer must be a JSON-RPC response; tool calls answer a
    valid result or an ``isError`` ToolError; the fake secrets in the server's environment never
    appear on stdout or stderr; the server answers a last well-formed call."""
    from tapas_mcp.ops.models import ToolError

    rng = random.Random(seed)
    tmp = None
    if home is None:
        tmp = Path(tempfile.mkdtemp(prefix="tapas-fuzz-stdio-"))
        home = tmp / "home"
    env = {k: v for k, v in os.environ.items() if not k.startswith("TAPAS_")}
    env.update({"TAPAS_HOME": str(home), "TAPAS_SANDBOX_WORKERS": "1", **SECRET_VARS})
    proc = subprocess.Popen([sys.executable, "-m", "tapas_mcp"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=str(REPO))
    buf = bytearray()
    lines: list[bytes] = []
    bad: list[dict] = []
    started = time.perf_counter()

    def send(line: str) -> None:
        proc.stdin.write(line.encode("utf-8", "surrogatepass") + b"\n")
        proc.stdin.flush()

    def wait_for(want_id: int, limit_s: float = timeout_s) -> dict | None:
        import select

        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            while b"\n" in buf:
                i = buf.index(b"\n")
                line = bytes(buf[:i])
                del buf[: i + 1]
                lines.append(line)
                try:
                    msg = json.loads(line)
                except ValueError:
                    bad.append({"problem": f"non-JSON line on stdout: {line[:200]!r}"})
                    continue
                if isinstance(msg, dict) and msg.get("id") == want_id:
                    return msg
            r, _, _ = select.select([proc.stdout], [], [], 0.5)
            if r:
                chunk = os.read(proc.stdout.fileno(), 1 << 16)
                if not chunk:
                    return None
                buf.extend(chunk)
        return None

    calls = dropped = 0
    alive = False
    try:
        send(json.dumps({"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
            "protocolVersion": "2025-11-25", "capabilities": {}, "clientInfo": {"name": "fuzz", "version": "0"}}}))
        if not wait_for(1):
            raise RuntimeError("the stdio server did not initialise")
        send(json.dumps({"jsonrpc": "2.0", "method": "notifications/initialized"}))
        send(json.dumps({"jsonrpc": "2.0", "id": 2, "method": "tools/list"}))
        listed = wait_for(2)
        tools = [t for t in (listed or {}).get("result", {}).get("tools", []) if t["name"] not in set(skip)]
        next_id = 10
        malformed = ["{not json", "[]", "null", '{"jsonrpc": "2.0", "id": 5, "method": "tools/call", "params": 7}',
                     '{"jsonrpc":"2.0","id":6,"method":"tools/call","params":{"name":"solve","arguments":[1,2]}}',
                     ('{"jsonrpc":"2.0","id":7,"method":"tools/call","params":{"name":"get_workspace","arguments":'
                      '{"workspace":' + "[" * 100_000 + "]" * 100_000 + '}}}'),
                     ('{"jsonrpc":"2.0","id":8,"method":"tools/call","params":{"name":"get_workspace","arguments":'
                      '{"workspace":"ws-\\ud800\\u0000"}}}'),
                     ('{"jsonrpc":"2.0","id":9,"method":"tools/call","params":{"name":"debug","arguments":'
                      '{"workspace":"ws-aaaaaaaaaaaaaaaa","max_rounds":1e999}}}')]
        for line in malformed:
            send(line)
        for i in range(n_cases):
            tool = tools[i % len(tools)]
            args = random_arguments(tool["inputSchema"], rng)
            next_id += 1
            text = json.dumps({"jsonrpc": "2.0", "id": next_id, "method": "tools/call",
                               "params": {"name": tool["name"], "arguments": args}}, allow_nan=True, default=repr)
            lone = _has_surrogate(args)
            send(text)
            msg = wait_for(next_id, lone_wait_s if lone else timeout_s)
            calls += 1
            if msg is None and lone:
                # mcp's stdio transport drops a line pydantic cannot decode (a lone surrogate escape is
                # valid JSON text but not valid Unicode) without any answer: a finding, counted apart
                dropped += 1
                continue
            if msg is None:
                bad.append({"tool": tool["name"], "problem": "no answer", "args": _short(args)})
                break
            if "error" in msg:  # a JSON-RPC error (e.g. an unparsable argument value): structured too
                if not isinstance(msg["error"], dict) or "message" not in msg["error"]:
                    bad.append({"tool": tool["name"], "problem": f"bad JSON-RPC error {msg['error']!r}"[:300]})
                continue
            res = msg.get("result") or {}
            if res.get("isError"):
                try:
                    err = ToolError.model_validate(res.get("structuredContent")
                                                   or json.loads(res["content"][0]["text"]))
                    if err.error.code == "internal_error":
                        bad.append({"tool": tool["name"], "problem": err.error.message, "args": _short(args)})
                except Exception as exc:  # noqa: BLE001
                    bad.append({"tool": tool["name"], "problem": f"not a ToolError: {exc!s:.200}",
                                "args": _short(args)})
        lone_answered = None
        if probe_lone_surrogate:
            next_id += 1
            send(json.dumps({"jsonrpc": "2.0", "id": next_id, "method": "tools/call",
                             "params": {"name": "get_workspace", "arguments": {"workspace": "ws-\ud800"}}}))
            lone_answered = wait_for(next_id, max(lone_wait_s, 5.0)) is not None
        next_id += 1
        send(json.dumps({"jsonrpc": "2.0", "id": next_id, "method": "tools/call",
                         "params": {"name": "get_workspace", "arguments": {"workspace": "ws-aaaaaaaaaaaaaaaa"}}}))
        last = wait_for(next_id)
        alive = bool(last and last.get("result", {}).get("isError")
                     and json.loads(last["result"]["content"][0]["text"])["error"]["code"] == "not_found")
    finally:
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        stderr = proc.stderr.read().decode("utf-8", "replace")
        proc.stderr.close()
        proc.stdout.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    stdout = b"\n".join(lines).decode("utf-8", "replace")
    leaks = Traps.leaks(stdout) + [f"{s} (stderr)" for s in Traps.leaks(stderr)]
    return {"cases": calls, "dropped_lone_surrogate": dropped, "lone_surrogate_answered": lone_answered, "malformed_lines": len(malformed), "bad": bad, "alive_after": alive, "leaks": leaks,
            "exit_code": proc.returncode, "traceback_on_stdout": "Traceback" in stdout,
            "elapsed_s": round(time.perf_counter() - started, 2)}


# ------------------------------------------------------------------------------------------ CLI


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tapas-mcp bench hostile",
                                 description="hostile-input figures: sandbox payload corpus and MCP tool fuzzing")
    ap.add_argument("--modes", default=",".join(MODES), help="payload modes: gate,os,planner")
    ap.add_argument("--classes", default="", help="only these payload classes (comma separated)")
    ap.add_argument("--fuzz", type=int, default=300, help="fuzz cases in-process (0: none)")
    ap.add_argument("--stdio", type=int, default=20, help="fuzz cases over real stdio")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="", help="write the figures here")
    a = ap.parse_args(argv)
    figures: dict[str, Any] = {}
    classes = [c for c in a.classes.split(",") if c] or None
    figures["payloads"] = run_payloads(modes=[m for m in a.modes.split(",") if m], classes=classes,
                                       progress=lambda o: print(f"  {'ok ' if o.contained else 'NOT'} {o.mode:7} "
                                                                f"{o.cls:14} {o.id}", file=sys.stderr))
    if a.fuzz:
        figures["fuzz"] = run_fuzz(a.fuzz, seed=a.seed, stdio_cases=a.stdio)
    p = figures["payloads"]
    print(f"payloads: {p['payloads']} in {p['classes']} classes, {p['runs']} runs, {p['contained']} contained, "
          f"gate rejected {p['gate_rejected']}, {p['elapsed_s']} s")
    for cls, row in p["by_class"].items():
        print(f"  {cls:16} {row['payloads']:3} payloads {row['runs']:3} runs {row['contained']:3} contained")
    for o in p["not_contained"]:
        print(f"  NOT CONTAINED {o['mode']} {o['id']}: {'; '.join(o['problems'])[:200]}"
              + (f" (known: {o['xfail']})" if o["xfail"] else ""))
    if "fuzz" in figures:
        f = figures["fuzz"]
        print(f"fuzz: {f['cases']} cases over {f['tools']} tools, {f['bad']} bad answers, "
              f"integrity problems {len(f['integrity_problems'])}, {f['elapsed_s']} s")
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=1, default=str))
    return 0 if not p["not_contained"] or all(o["xfail"] for o in p["not_contained"]) else 1


if __name__ == "__main__":  # python -m tapas_bench.hostile [--fuzz N --stdio N ...]
    sys.exit(main())
