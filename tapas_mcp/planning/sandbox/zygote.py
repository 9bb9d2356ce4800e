"""The zygote: a warm fork server for sandboxed jobs.

Started by :class:`tapas_mcp.planning.sandbox.pool.SandboxPool` with an isolated interpreter
(``python -I``) and a minimal environment; it imports Unified Planning (and the planner plugins)
once, then serves requests read as length-prefixed JSON frames from stdin and answers on stdout:

request  ``{"op": "job", "id", "kind", "payload", "profile", "mode", "timeout_s", "cpu_s", "memory_mb"}``
         ``{"op": "cancel", "id"}`` (kills the running job) · ``{"op": "exit"}``
answer   ``{"id", "status", "result"?, "error"?, "signal"?, "exit_code"?, "layers", "missing",
         "stdout", "stderr", "elapsed_s", "cpu_used_s", "maxrss_mb"}`` where ``status`` is one of
         ``ok``, ``error`` (the handler raised), ``timeout``, ``cancelled``, ``killed`` (signal /
         exit without a result), ``too_large``.

For each job it forks a child that hardens itself (:mod:`.harden`), runs ``JOBS[kind](payload)``
and writes its JSON result to a pipe. The zygote enforces the wall timeout (SIGKILL to the child's
process group), is a child subreaper (orphaned grandchildren come back to it and are killed), reaps
everything and answers. A crashing child never takes the zygote down.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import sys
import tempfile
import time

__all__ = ["main", "RESULT_CAP", "STDOUT_CAP"]

RESULT_CAP = 8 * 1024 * 1024
STDOUT_CAP = 64 * 1024
STDOUT_HARD_CAP = 1024 * 1024
PR_SET_CHILD_SUBREAPER = 36


class OutputLimitExceeded(RuntimeError):
    """Raised inside the job when its code prints far too much."""


class _CappedWriter:
    """A text sink for ``sys.stdout`` in the child: keeps the first STDOUT_CAP characters."""

    encoding = "utf-8"
    errors = "replace"

    def __init__(self) -> None:
        self.parts: list[str] = []
        self.kept = 0
        self.total = 0

    def write(self, s) -> int:
        s = str(s)
        self.total += len(s)
        if self.kept < STDOUT_CAP:
            piece = s[: STDOUT_CAP - self.kept]
            self.parts.append(piece)
            self.kept += len(piece)
        if self.total > STDOUT_HARD_CAP:
            raise OutputLimitExceeded(
                f"the code printed more than {STDOUT_HARD_CAP // 1024} KiB of output "
                f"(only the first {STDOUT_CAP // 1024} KiB are kept); do not print inside large loops"
            )
        return len(s)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False

    def writable(self) -> bool:
        return True

    def text(self) -> str:
        out = "".join(self.parts)
        if self.total > self.kept:
            out += f"\n[... output truncated: {self.total} characters printed, {self.kept} kept]"
        return out


def _load_jobs(test_jobs: bool) -> dict:
    # lazy: the zygote imports in a set order around fork and hardening (module docstring)
    from tapas_mcp.planning.jobs import JOBS

    jobs = dict(JOBS)
    if test_jobs:
        # lazy: the zygote imports in a set order around fork and hardening (module docstring)
        from tapas_mcp.planning.sandbox.testjobs import TEST_JOBS

        jobs.update(TEST_JOBS)
    return jobs


def _warm(test_jobs: bool) -> dict:
    """Import everything a job needs (after hardening the child cannot read most files)."""
    import fractions, functools, itertools, math, typing, traceback, linecache  # noqa: E401,F401

    # lazy: the zygote imports in a set order around fork and hardening (module docstring)
    from tapas_mcp.planning import jobs as jobs_mod

    try:
        import unified_planning.shortcuts as shortcuts
        import unified_planning.engines.factory as up_factory

        # UP reads up.ini / .up.ini from every parent of the *calling script's* directory and from ~,
        # then imports the modules they name. The zygote runs with cwd "/" and HOME=/nonexistent (so the
        # first Factory saw only /up.ini, root-owned); every later Factory (new Environments in jobs)
        # reads no config file at all.
        up_factory.get_possible_config_locations = lambda: []
        shortcuts.get_environment().credits_stream = None
        for plugin in ("up_fast_downward", "up_enhsp", "up_tamer"):
            try:
                __import__(plugin)
            except Exception:  # pragma: no cover - plugin not installed
                pass
        try:
            factory = shortcuts.get_environment().factory
            _ = factory.engines  # resolves the engine list (imports the plugin modules)
        except Exception:  # pragma: no cover
            pass
    except Exception:  # pragma: no cover - UP missing: jobs that need it will fail
        pass
    for mod in getattr(jobs_mod, "PRELOAD", ()):
        try:
            __import__(mod)
        except Exception:
            pass
    for target in getattr(jobs_mod, "WARM_UP", ()):
        mod, _, fn = target.partition(":")
        try:
            getattr(__import__(mod, fromlist=[fn]), fn)()
        except Exception:  # noqa: BLE001 - a cold cache is slower, not wrong
            pass
    jobs = _load_jobs(test_jobs)
    # everything alive now is shared, read-mostly state of every job: keep the collector from walking
    # it in each child (a full collection touches every object, so every page is copied on write)
    import gc

    gc.collect()
    gc.freeze()
    return jobs


def _run_child(req: dict, jobs: dict, result_w: int, capture_w: int, cwd: str, read_paths: list[str]) -> None:
    """In the forked child: harden, run the handler, write the JSON result. Never returns."""
    out: dict
    layers: list[str] = []
    missing: list[str] = []
    fd = result_w
    t0 = time.monotonic()
    writer = _CappedWriter()
    try:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
        # lazy: the zygote imports in a set order around fork and hardening (module docstring)
        from tapas_mcp.planning.sandbox import harden

        layers, missing, fd = harden.apply(
            profile=req["profile"], mode=req["mode"], result_fd=result_w, capture_fd=capture_w, cwd=cwd,
            cpu_s=int(req["cpu_s"]), memory_mb=req.get("memory_mb"), read_paths=read_paths,
            disable=frozenset(req.get("test_disable_layers") or ()) if "exec_unchecked" in jobs else frozenset(),
        )
        sys.dont_write_bytecode = True
        sys.stdout = writer
        sys.stdin = None
        handler = jobs[req["kind"]]
        result = handler(req.get("payload") or {})
        out = {"ok": True, "result": result}
    except BaseException as exc:  # noqa: BLE001 - everything becomes data
        out = {"ok": False, "error": _describe(exc)}
        # lazy: the zygote imports in a set order around fork and hardening (module docstring)
        from tapas_mcp.planning.sandbox import harden as _h

        fd = _h.current_result_fd if _h.current_result_fd is not None else fd
        exc = None  # noqa: F841 - drop frames (and whatever they hold) before serialising
    out.update(layers=layers, missing=missing, stdout=writer.text(), elapsed_s=round(time.monotonic() - t0, 4),
               usage=_usage())
    try:
        data = json.dumps(out, default=str, allow_nan=False).encode("utf-8")
    except BaseException as exc:  # noqa: BLE001
        data = json.dumps({"ok": False, "error": {"type": type(exc).__name__, "message": f"result is not JSON: {exc}"[:500]},
                           "layers": layers, "missing": missing}).encode()
    if len(data) > RESULT_CAP:
        data = json.dumps({"ok": False, "error": {"type": "ResultTooLarge",
                           "message": f"the job's result is {len(data)} bytes; the limit is {RESULT_CAP} bytes"},
                           "layers": layers, "missing": missing}).encode()
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        # end of the result now, not when the exit has torn the address space down: the zygote answers
        # on this EOF (and kills the group) instead of waiting for the exit
        for done in (fd, 1, 2):
            os.close(done)
    finally:
        os._exit(0)


def _usage() -> dict:
    """CPU seconds and peak memory of the job and its waited-for children (the planners), measured by
    the job itself: the zygote answers before it reaps the job."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"cpu_used_s": round(me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime, 3),
            "maxrss_mb": round(max(me.ru_maxrss, kids.ru_maxrss) / 1024, 1)}


def _describe(exc: BaseException) -> dict:
    info = {"type": type(exc).__name__, "message": str(exc)[:2000]}
    # lazy: the zygote imports in a set order around fork and hardening (module docstring)
    from tapas_mcp.planning.sandbox.harden import LayerUnavailable

    if isinstance(exc, LayerUnavailable):
        info["layer"] = exc.layer
    try:
        # lazy: the zygote imports in a set order around fork and hardening (module docstring)
        from tapas_mcp.errors import TapasError

        if isinstance(exc, TapasError):
            info["tapas"] = {"class": type(exc).__name__, "code": exc.code, "message": exc.message,
                             "hint": exc.hint, "details": json.loads(json.dumps(exc.details, default=str))}
    except BaseException:  # noqa: BLE001
        pass
    if not isinstance(exc, (MemoryError, RecursionError)):
        try:
            import traceback

            info["traceback"] = "".join(traceback.format_exception(exc, limit=-6))[-3000:]
        except BaseException:  # noqa: BLE001
            pass
    return info


def _complete(result: bytes | bytearray) -> dict | None:
    """The job's result when ``result`` is a whole JSON object, else None."""
    try:
        parsed = json.loads(result.decode("utf-8")) if result else None
    except (ValueError, UnicodeDecodeError):
        return None
    return parsed if isinstance(parsed, dict) else None


def _children() -> list[int]:
    pids: list[int] = []
    try:
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/children") as fh:
                pids += [int(x) for x in fh.read().split()]
    except OSError:
        pass
    return pids


def _reap_all() -> None:
    """Kill and reap every remaining child (orphaned grandchildren included: we are a subreaper)."""
    for _ in range(50):
        kids = _children()
        if not kids:
            break
        for pid in kids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            try:
                pid, _status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                time.sleep(0.005)
    while True:
        try:
            if os.waitpid(-1, os.WNOHANG)[0] == 0:
                break
        except ChildProcessError:
            break


class _Zygote:
    def __init__(self, in_fd: int, out_fd: int, jobs: dict) -> None:
        self.reader = __import__("tapas_mcp.planning.sandbox.protocol", fromlist=["x"]).FrameReader(in_fd)
        self.in_fd = in_fd
        self.out_fd = out_fd
        self.jobs = jobs
        # lazy: the zygote imports in a set order around fork and hardening (module docstring)
        from tapas_mcp.planning.sandbox.harden import readable_paths

        self.read_paths = readable_paths()
        self.pending: list[dict] = []
        self.stop = False
        self.unreaped: tuple[int | None, str | None] = (None, None)  # (pid, cwd) of a job answered early

    def send(self, obj: dict) -> None:
        # lazy: the zygote imports in a set order around fork and hardening (module docstring)
        from tapas_mcp.planning.sandbox.protocol import write_frame

        write_frame(self.out_fd, obj)

    def finish(self) -> None:
        """Reap the last job (already killed) after its answer went out; nothing runs in between."""
        pid, cwd = self.unreaped
        self.unreaped = (None, None)
        if pid is not None:
            try:
                os.waitpid(pid, 0)
            except ChildProcessError:  # pragma: no cover
                pass
            _reap_all()
        if cwd is not None:
            shutil.rmtree(cwd, ignore_errors=True)

    def next_request(self):
        if self.pending:
            return self.pending.pop(0)
        return self.reader.read()

    def serve(self) -> None:
        while not self.stop:
            msg = self.next_request()
            if msg is None:
                return
            op = msg.get("op")
            if op == "exit":
                return
            if op == "job":
                try:
                    reply = self.run_job(msg)
                except Exception as exc:  # noqa: BLE001 - e.g. fork() failed: answer, keep serving
                    _reap_all()
                    reply = {"id": msg.get("id"), "status": "error", "layers": [], "missing": [], "stdout": "",
                             "stderr": "", "error": {"type": "SandboxError",
                                                     "message": f"the zygote could not run the job: {exc!r}"[:500]}}
                try:
                    self.send(reply)
                finally:
                    self.finish()
            elif op == "ping":
                self.send({"id": msg.get("id"), "status": "pong", "pid": os.getpid(), "children": _children()})
            # a "cancel" for a job that already finished is ignored

    def run_job(self, req: dict) -> dict:
        jid = req.get("id")
        base = {"id": jid, "layers": [], "missing": [], "stdout": "", "stderr": ""}
        if req.get("kind") not in self.jobs:
            return {**base, "status": "error", "error": {"type": "UnknownJob", "message": f"unknown job kind {req.get('kind')!r}"}}
        timeout_s = float(req.get("timeout_s") or 20.0)
        cwd = tempfile.mkdtemp(prefix="tapas-job-")
        result_r, result_w = os.pipe()
        cap_r, cap_w = os.pipe()
        t0 = time.monotonic()
        try:
            pid = os.fork()
        except OSError:
            for fd in (result_r, result_w, cap_r, cap_w):
                os.close(fd)
            shutil.rmtree(cwd, ignore_errors=True)
            raise
        if pid == 0:  # child
            try:
                os.close(result_r)
                os.close(cap_r)
                if req.get("profile") == "planner" and os.geteuid() == 0:
                    os.chown(cwd, 65534, 65534)
                _run_child(req, self.jobs, result_w, cap_w, cwd, self.read_paths)
            finally:
                os._exit(70)
        os.close(result_w)
        os.close(cap_w)
        try:
            pidfd = os.pidfd_open(pid)
        except (AttributeError, OSError):
            pidfd = None
        deadline = t0 + timeout_s
        result = bytearray()
        captured = bytearray()
        status = None
        exited = False
        open_fds = {result_r, cap_r}
        exited_at = 0.0
        # frames that arrived together with the job are already buffered and select() will not report
        # them: a cancel sent right behind the job (a call cancelled while it waited for a worker) would
        # otherwise be lost and the job would hold this worker until its wall-clock limit
        while (m := self.reader.pop()) is not None:
            if m.get("op") == "cancel" and m.get("id") == jid:
                status = "cancelled"
                self._kill_group(pid)
            elif m.get("op") != "cancel":
                self.pending.append(m)
        parsed: dict | None = None  # the result, once complete
        try:
            while True:
                if exited and not open_fds:
                    break
                if status is None and not open_fds:  # both pipes ended before the exit: a result?
                    parsed = _complete(result)
                    if parsed is not None:
                        break
                now = time.monotonic()
                if status is None and now >= deadline:
                    status = "timeout"
                    self._kill_group(pid)
                if exited:
                    # child gone; a pipe may still be held by a leftover of its group: kill, then give up
                    self._kill_group(pid)
                    if now > exited_at + 1.0:
                        break
                    wait = 0.1
                elif status is not None:
                    wait = 0.05
                    if now > deadline + 10:  # pragma: no cover - unkillable child
                        break
                else:
                    wait = deadline - now
                if pidfd is None:
                    wait = min(wait, 0.02)
                rlist = list(open_fds) + ([] if self.stop else [self.in_fd])
                if pidfd is not None and not exited:
                    rlist.append(pidfd)
                ready, _, _ = select.select(rlist, [], [], max(0.0, wait))
                if pidfd is None and not exited:
                    if os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None:
                        exited, exited_at = True, time.monotonic()
                for fd in ready:
                    if fd == pidfd:
                        exited, exited_at = True, time.monotonic()
                        self._kill_group(pid)  # leftovers of the group (planner subprocesses)
                    elif fd == result_r:
                        chunk = os.read(fd, 1 << 20)
                        if not chunk:
                            open_fds.discard(fd)
                        else:
                            result += chunk
                            if len(result) > RESULT_CAP + 4096 and status is None:
                                status = "too_large"
                                self._kill_group(pid)
                    elif fd == cap_r:
                        chunk = os.read(fd, 1 << 16)
                        if not chunk:
                            open_fds.discard(fd)
                        elif len(captured) < STDOUT_CAP:
                            captured += chunk[: STDOUT_CAP - len(captured)]
                    elif fd == self.in_fd:
                        msgs = self.reader.feed()
                        if self.reader.eof:
                            self.stop = True
                            if status is None:
                                status = "cancelled"
                            self._kill_group(pid)
                        for m in msgs:
                            if m.get("op") == "cancel" and m.get("id") == jid:
                                if status is None:
                                    status = "cancelled"
                                self._kill_group(pid)
                            elif m.get("op") != "cancel":
                                self.pending.append(m)
        finally:
            for fd in list(open_fds) + ([pidfd] if pidfd is not None else []):
                try:
                    os.close(fd)
                except OSError:
                    pass
            for fd in (result_r, cap_r):
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._kill_group(pid)
        reply = {**base, "stderr": captured.decode("utf-8", "replace")}
        if parsed is not None:
            # the job wrote its whole result and closed its pipes: it is killed (above) and answered
            # now; serve() reaps it and removes its directory right after the answer (finish)
            self.unreaped = (pid, cwd)
            usage = parsed.get("usage") if isinstance(parsed.get("usage"), dict) else {}
            reply.update(cpu_used_s=usage.get("cpu_used_s"), maxrss_mb=usage.get("maxrss_mb"), exit_code=0)
        else:
            try:
                _, wstatus, ru = os.wait4(pid, 0)
            except ChildProcessError:  # pragma: no cover
                wstatus, ru = 0, None
            _reap_all()
            shutil.rmtree(cwd, ignore_errors=True)
            reply.update(cpu_used_s=round(ru.ru_utime + ru.ru_stime, 3) if ru else None,
                         maxrss_mb=round(ru.ru_maxrss / 1024, 1) if ru else None)
            if os.WIFSIGNALED(wstatus):
                reply["signal"] = os.WTERMSIG(wstatus)
            elif os.WIFEXITED(wstatus):
                reply["exit_code"] = os.WEXITSTATUS(wstatus)
        reply["elapsed_s"] = round(time.monotonic() - t0, 4)
        if status is None:
            if parsed is None:
                parsed = _complete(result)
            if parsed is None:
                status = "killed"
            else:
                reply.update(layers=parsed.get("layers", []), missing=parsed.get("missing", []),
                             stdout=parsed.get("stdout", ""), child_elapsed_s=parsed.get("elapsed_s"))
                if parsed.get("ok"):
                    status = "ok"
                    reply["result"] = parsed.get("result")
                else:
                    status = "error"
                    reply["error"] = parsed.get("error") or {}
        reply["status"] = status
        return reply

    @staticmethod
    def _kill_group(pid: int) -> None:
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    test_jobs = "--test-jobs" in argv
    # protocol on a private fd; anything printed by imports goes to stderr instead
    out_fd = os.dup(1)
    os.dup2(2, 1)
    in_fd = os.dup(0)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.close(devnull)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    try:
        # lazy: the zygote imports in a set order around fork and hardening (module docstring)
        from tapas_mcp.planning.sandbox import _libc

        _libc.prctl(PR_SET_CHILD_SUBREAPER, 1)
        # no PR_SET_PDEATHSIG here: it fires when the *thread* that started us exits; EOF on stdin
        # (the server's end of the pipe closed) is what stops the zygote.
    except OSError:
        pass
    t0 = time.monotonic()
    jobs = _warm(test_jobs)
    zyg = _Zygote(in_fd, out_fd, jobs)
    zyg.send({"ready": True, "pid": os.getpid(), "warm_s": round(time.monotonic() - t0, 3), "kinds": sorted(jobs)})
    try:
        zyg.serve()
    except BrokenPipeError:
        pass
    zyg.finish()
    _reap_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
