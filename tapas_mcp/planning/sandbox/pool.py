"""Parent side of the sandbox: a thread-safe pool of zygote fork servers.

See the package docstring for the overall design.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import os
import queue
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Literal

from tapas_mcp import _data, errors
from tapas_mcp.config import Settings
from tapas_mcp.planning.sandbox.protocol import FrameReader, ProtocolError, write_frame
from tapas_mcp.results import SandboxReport

__all__ = ["SandboxPool", "JobOutcome", "zygote_env", "zygote_command"]

log = logging.getLogger(__name__)

Profile = Literal["code", "planner"]
_ROOT = str(_data.import_root())  # the directory containing the tapas_mcp package
_START_TIMEOUT_S = 60.0
_GRACE_S = 10.0
_SIGNAMES = {s.value: s.name for s in signal.Signals}


def zygote_env() -> dict[str, str]:
    """The whole environment a zygote (and so every job) gets: nothing from the server's env."""
    return {
        "PATH": "/usr/local/bin:/usr/bin:/bin",
        "LANG": "C.UTF-8",
        "LC_ALL": "C.UTF-8",
        "HOME": "/nonexistent",
        "OPENBLAS_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "NUMEXPR_NUM_THREADS": "1",
        "VECLIB_MAXIMUM_THREADS": "1",
        "GOTO_NUM_THREADS": "1",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONHASHSEED": "0",
        "MALLOC_ARENA_MAX": "2",
    }


def zygote_command(test_jobs: bool = False) -> list[str]:
    boot = (
        "import sys; sys.path.insert(0, sys.argv[1]); "
        "from tapas_mcp.planning.sandbox.zygote import main; sys.exit(main(sys.argv[2:]))"
    )
    return [sys.executable, "-I", "-c", boot, _ROOT] + (["--test-jobs"] if test_jobs else [])


class _ZygoteDied(Exception):
    pass


@dataclass
class JobOutcome:
    """Everything known about one finished job (``run`` returns only ``result``)."""

    result: dict | None
    reply: dict
    sandbox: SandboxReport
    stdout: str = ""
    stderr: str = ""
    elapsed_s: float = 0.0
    extra: dict = field(default_factory=dict)


class _Worker:
    """One zygote process and the pipes to it. Used by one job at a time."""

    _ids = itertools.count(1)

    def __init__(self, test_jobs: bool) -> None:
        self.test_jobs = test_jobs
        self.proc: subprocess.Popen | None = None
        self.reader: FrameReader | None = None
        self.kinds: set[str] = set()
        self.write_lock = threading.Lock()
        self.started_at = 0.0

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def start(self) -> None:
        self.stop()
        self.proc = subprocess.Popen(
            zygote_command(self.test_jobs), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None,
            env=zygote_env(), cwd="/", close_fds=True, start_new_session=True, bufsize=0,
        )
        self.reader = FrameReader(self.proc.stdout.fileno())
        hello = self._read(time.monotonic() + _START_TIMEOUT_S, None)
        if not hello or not hello.get("ready"):
            self.stop()
            raise errors.SandboxUnavailable("the sandbox zygote failed to start", details={"hello": hello})
        self.kinds = set(hello.get("kinds", []))
        self.pid = hello.get("pid")
        self.started_at = time.monotonic()
        log.debug("zygote %s ready in %.2fs", self.pid, hello.get("warm_s", 0))

    def stop(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            if proc.poll() is None:
                try:
                    write_frame(proc.stdin.fileno(), {"op": "exit"})
                except OSError:
                    pass
                try:
                    proc.stdin.close()
                except OSError:
                    pass
                try:
                    proc.wait(timeout=2)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):  # pragma: no cover
            try:
                proc.kill()
            except OSError:
                pass
        for f in (proc.stdin, proc.stdout):
            try:
                f and f.close()
            except OSError:
                pass

    def kill(self) -> None:
        proc = self.proc
        if proc is not None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except OSError:
                pass
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:  # pragma: no cover
                pass
        self.stop()

    def send(self, obj: dict) -> None:
        if not self.alive:
            raise _ZygoteDied("zygote is not running")
        try:
            with self.write_lock:
                write_frame(self.proc.stdin.fileno(), obj)
        except (BrokenPipeError, OSError) as exc:
            raise _ZygoteDied(str(exc)) from None

    def _read(self, deadline: float, cancel: threading.Event | None, on_cancel=None):
        fd = self.reader.fd
        cancelled_sent = False
        while True:
            msg = self.reader.pop()
            if msg is not None:
                return msg
            if self.reader.eof:
                raise _ZygoteDied("zygote closed its pipe")
            if cancel is not None and cancel.is_set() and not cancelled_sent:
                cancelled_sent = True
                if on_cancel:
                    on_cancel()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            ready, _, _ = select.select([fd], [], [], min(remaining, 0.05 if cancel is not None else remaining))
            if ready:
                try:
                    self.reader.fill()
                except (OSError, ProtocolError) as exc:
                    raise _ZygoteDied(str(exc)) from None

    def call(self, req: dict, wait_s: float, cancel: threading.Event | None) -> dict | None:
        """Send one job and wait for its reply (None: the zygote did not answer in time)."""
        self.send(req)
        return self._read(time.monotonic() + wait_s, cancel,
                          on_cancel=lambda: self._try_send({"op": "cancel", "id": req["id"]}))

    def _try_send(self, obj: dict) -> None:
        try:
            self.send(obj)
        except _ZygoteDied:
            pass

    def ping(self, timeout: float = 5.0) -> dict | None:
        """Ask the zygote itself (not a job) for its pid and its current children."""
        self.send({"op": "ping", "id": 0})
        return self._read(time.monotonic() + timeout, None)


class SandboxPool:
    """Run job handlers (:data:`tapas_mcp.planning.jobs.JOBS`) in hardened child processes.

    ``SandboxPool(settings)`` keeps up to ``settings.sandbox_workers`` zygotes (started lazily);
    each serves one job at a time, callers beyond that wait for a free one. ``zygote=False`` starts a
    fresh interpreter per job instead (slow; for benchmarks and as a fallback). ``test_jobs=True``
    adds the test-only kinds of :mod:`.testjobs` — never in production.
    """

    def __init__(self, settings: Settings, *, zygote: bool = True, test_jobs: bool = False) -> None:
        self.settings = settings
        self.mode = settings.sandbox_mode
        self.use_zygote = zygote
        self.test_jobs = test_jobs
        self._idle: queue.LifoQueue[_Worker] = queue.LifoQueue()
        self._all: list[_Worker] = []
        self._lock = threading.Lock()
        self._slots = threading.BoundedSemaphore(max(1, settings.sandbox_workers))
        self._ids = itertools.count(1)
        self._closed = False
        self._last_code_report: SandboxReport | None = None
        self.restarts = 0

    # ----------------------------------------------------------------- workers
    def _acquire(self) -> _Worker:
        if self._closed:
            raise errors.SandboxUnavailable("the sandbox pool is closed")
        self._slots.acquire()
        try:
            if not self.use_zygote:
                w = _Worker(self.test_jobs)
                w.start()
                return w
            try:
                w = self._idle.get_nowait()
            except queue.Empty:
                w = _Worker(self.test_jobs)
                with self._lock:
                    self._all.append(w)
            if not w.alive:
                if w.proc is not None:
                    self.restarts += 1
                w.start()
            return w
        except BaseException:
            self._slots.release()
            raise

    def _release(self, w: _Worker) -> None:
        try:
            if not self.use_zygote or self._closed:
                w.stop()
            else:
                self._idle.put(w)
        finally:
            self._slots.release()

    # --------------------------------------------------------------------- API
    def run(self, kind: str, payload: dict, *, profile: Profile, timeout_s: float, cpu_s: int | None = None,
            memory_mb: int | None = None) -> dict:
        """Run ``JOBS[kind](payload)`` in a sandboxed child and return its result dict.

        If the result has a ``"stdout"`` key equal to ``""`` / a ``"sandbox"`` key equal to ``None``
        they are filled with the captured output / the :class:`SandboxReport` (ModelBuild has both).
        Raises JobTimeout, JobFailed, SandboxUnavailable, or the TapasError the handler raised.
        """
        return self.run_detailed(kind, payload, profile=profile, timeout_s=timeout_s, cpu_s=cpu_s,
                                 memory_mb=memory_mb).result

    async def run_async(self, kind: str, payload: dict, *, profile: Profile, timeout_s: float,
                        cpu_s: int | None = None, memory_mb: int | None = None) -> dict:
        """Like :meth:`run`; cancelling the awaiting task kills the job's process group promptly."""
        cancel = threading.Event()
        loop = asyncio.get_running_loop()
        fut = loop.run_in_executor(None, lambda: self.run_detailed(
            kind, payload, profile=profile, timeout_s=timeout_s, cpu_s=cpu_s, memory_mb=memory_mb, _cancel=cancel))
        fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # never "exception not retrieved"
        try:
            return (await asyncio.shield(fut)).result
        except asyncio.CancelledError:
            cancel.set()  # the worker thread sends "cancel"; the zygote SIGKILLs the job's process group
            raise

    def run_detailed(self, kind: str, payload: dict, *, profile: Profile, timeout_s: float, cpu_s: int | None = None,
                     memory_mb: int | None = None, _cancel: threading.Event | None = None,
                     _test_disable_layers: tuple[str, ...] = ()) -> JobOutcome:
        """Like :meth:`run` but returns a :class:`JobOutcome` (result, stdout, stderr, report)."""
        if profile not in ("code", "planner"):
            raise errors.InvalidInput(f"unknown sandbox profile {profile!r}")
        if not isinstance(payload, dict):
            raise errors.InvalidInput("payload must be a dict")
        s = self.settings
        if cpu_s is None:
            cpu_s = s.sandbox_cpu_s if profile == "code" else int(max(timeout_s, 1)) + 5
        if memory_mb is None:
            # planner: the JVM of ENHSP needs RLIMIT_AS >= ~4 GiB (measured: 2048 MiB fails, 4096 works;
            # the JVM sizes its heap from the limit); Fast Downward and Tamer are fine far below that
            memory_mb = s.sandbox_memory_mb if profile == "code" else s.planner_memory_mb
        if profile == "planner" and memory_mb and memory_mb < 4096:
            log.warning("planner memory limit %s MiB is below 4096 MiB: ENHSP (Java) will fail to start", memory_mb)
        req = {"op": "job", "kind": kind, "payload": payload, "profile": profile, "mode": self.mode,
               "timeout_s": float(timeout_s), "cpu_s": int(max(1, cpu_s)), "memory_mb": memory_mb}
        if _test_disable_layers and self.test_jobs:
            req["test_disable_layers"] = list(_test_disable_layers)
        attempts = 0
        while True:
            attempts += 1
            w = self._acquire()
            try:
                if w.kinds and kind not in w.kinds:
                    raise errors.InvalidInput(f"unknown job kind {kind!r}", details={"kinds": sorted(w.kinds)})
                req["id"] = next(self._ids)
                try:
                    reply = w.call(req, float(timeout_s) + _GRACE_S, _cancel)
                except _ZygoteDied as exc:
                    log.warning("sandbox zygote died (%s); restarting", exc)
                    w.kill()
                    self.restarts += 1
                    if attempts < 2 and not (_cancel and _cancel.is_set()):
                        continue
                    raise errors.JobFailed("the sandbox worker died while running the job",
                                           details={"reason": str(exc)}) from None
                if reply is None:  # zygote hung: replace it
                    w.kill()
                    raise errors.JobTimeout(f"the job ran longer than {timeout_s:g} s and was stopped",
                                            details={"timeout_s": timeout_s})
            finally:
                self._release(w)
            return self._interpret(reply, kind=kind, profile=profile, timeout_s=timeout_s, cpu_s=cpu_s,
                                   memory_mb=memory_mb)

    def report(self) -> SandboxReport:
        """Layers active for a ``code`` job on this machine (runs a probe job the first time)."""
        if self._last_code_report is None:
            try:
                self.run("ping", {}, profile="code", timeout_s=30)
            except errors.SandboxUnavailable as exc:
                return SandboxReport(mode=self.mode, layers=[], missing=[exc.details.get("layer", "unknown")],
                                     zygote=self.use_zygote)
            except errors.TapasError:
                pass
        return self._last_code_report or SandboxReport(mode=self.mode, zygote=self.use_zygote)

    def zygote_status(self) -> list[dict]:
        """For tests/diagnostics: pid and current children of each idle zygote."""
        out = []
        # only idle workers can be asked safely
        taken: list[_Worker] = []
        while True:
            try:
                taken.append(self._idle.get_nowait())
            except queue.Empty:
                break
        try:
            for w in taken:
                if w.alive:
                    try:
                        out.append(w.ping() or {})
                    except _ZygoteDied:
                        out.append({"dead": True})
        finally:
            for w in taken:
                self._idle.put(w)
        return out

    def warm(self) -> None:
        """Start every zygote now (in parallel) instead of on first use; call at server start-up."""
        if not self.use_zygote:
            return
        with self._lock:
            missing = max(0, self.settings.sandbox_workers - len(self._all))
            new = [_Worker(self.test_jobs) for _ in range(missing)]
            self._all.extend(new)
        threads = [threading.Thread(target=w.start, daemon=True) for w in new]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for w in new:
            self._idle.put(w)

    def close(self) -> None:
        """Stop every zygote (running jobs are killed)."""
        self._closed = True
        with self._lock:
            workers, self._all = list(self._all), []
        for w in workers:
            w.stop()

    def __enter__(self) -> "SandboxPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------- helpers
    def _interpret(self, reply: dict, *, kind: str, profile: str, timeout_s: float, cpu_s: int,
                   memory_mb: int | None) -> JobOutcome:
        report = SandboxReport(mode=self.mode, layers=reply.get("layers") or [], missing=reply.get("missing") or [],
                               zygote=self.use_zygote)
        if profile == "code" and reply.get("layers"):
            self._last_code_report = report
        status = reply.get("status")
        details = {k: reply[k] for k in ("signal", "exit_code", "cpu_used_s", "maxrss_mb", "elapsed_s") if k in reply}
        details.update(kind=kind, profile=profile)
        if reply.get("stderr"):
            details["stderr_tail"] = reply["stderr"][-2000:]
        if status == "ok":
            result = reply.get("result")
            if not isinstance(result, dict):
                result = {"value": result}
            if result.get("stdout") == "" and reply.get("stdout"):
                result["stdout"] = reply["stdout"]
            if "sandbox" in result and result["sandbox"] is None:
                result["sandbox"] = report.model_dump(mode="json")
            return JobOutcome(result=result, reply=reply, sandbox=report, stdout=reply.get("stdout", ""),
                              stderr=reply.get("stderr", ""), elapsed_s=reply.get("elapsed_s", 0.0))
        if status == "timeout":
            raise errors.JobTimeout(
                f"the job ran longer than {timeout_s:g} s (wall clock) and was stopped",
                hint="make the code or the problem smaller, or allow a longer timeout", details=details)
        if status == "cancelled":
            raise errors.JobFailed("the job was cancelled", code="cancelled", details=details)
        if status == "too_large":
            raise errors.JobFailed("the job's result was too large (over 8 MiB)", hint="produce a smaller result",
                                   details=details)
        if status == "killed":
            sig = reply.get("signal")
            name = _SIGNAMES.get(sig, str(sig)) if sig else None
            details["signal_name"] = name
            used = reply.get("cpu_used_s") or 0
            if sig == signal.SIGXCPU or (sig == signal.SIGKILL and used >= cpu_s - 0.05):
                details["limit"] = "cpu"
                raise errors.JobFailed(f"the code ran longer than {cpu_s} s of CPU time and was stopped",
                                       hint="avoid unbounded loops; make the problem smaller", details=details)
            if sig in (signal.SIGSEGV, signal.SIGBUS, signal.SIGABRT) and memory_mb:
                details["limit"] = "memory?"
                raise errors.JobFailed(
                    f"the job crashed with {name}; this usually means it used more than {memory_mb} MiB of memory",
                    hint="build fewer or smaller objects", details=details)
            if sig:
                raise errors.JobFailed(f"the job was killed by {name}", details=details)
            raise errors.JobFailed(f"the job exited (code {reply.get('exit_code')}) without a result", details=details)
        err = reply.get("error") or {}
        etype, emsg = err.get("type", "Error"), err.get("message", "")
        details.update(type=etype, message=emsg)
        if err.get("traceback"):
            details["traceback"] = err["traceback"]
        if etype == "LayerUnavailable":
            raise errors.SandboxUnavailable(
                f"{emsg} (sandbox mode 'strict' requires it)",
                hint="run on a kernel with this feature, or set TAPAS_SANDBOX_MODE=best_effort",
                details={**details, "layer": err.get("layer")})
        tap = err.get("tapas")
        if tap:
            cls = getattr(errors, tap.get("class", ""), None)
            if not (isinstance(cls, type) and issubclass(cls, errors.TapasError)):
                cls = errors.JobFailed
            raise cls(tap.get("message") or emsg, code=tap.get("code"), hint=tap.get("hint"),
                      details=tap.get("details") or {})
        if etype == "MemoryError":
            details["limit"] = "memory"
            raise errors.JobFailed(f"the code used more than {memory_mb or '?'} MiB of memory",
                                   hint="build fewer or smaller objects; avoid growing lists in loops", details=details)
        if etype == "RecursionError":
            details["limit"] = "recursion"
            raise errors.JobFailed("the code recursed too deeply (RecursionError: maximum recursion depth exceeded)",
                                   hint="use a loop instead of unbounded recursion", details=details)
        if etype == "OutputLimitExceeded":
            details["limit"] = "output"
            raise errors.JobFailed(emsg, hint="print less", details=details)
        if etype == "UnknownJob":
            raise errors.InvalidInput(emsg, details=details)
        raise errors.JobFailed(f"{etype}: {emsg}" if emsg else etype, details=details)
