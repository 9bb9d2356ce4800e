"""Hardening steps applied by a forked job child to itself, in a fixed order.

Profile ``code`` (generated Python; full lockdown), in this order — each step that succeeds is
appended to ``layers`` under the given name:

``setsid``  new session / process group (the zygote kills the whole group at the end)
``fds``     every fd closed except the result pipe; 0 -> /dev/null; 1, 2 -> the capped capture pipe
``cwd``     a private, empty temporary working directory
``rlimits`` CPU, AS, NOFILE, FSIZE, CORE=0, NPROC=0
``netns``   a new, empty network namespace (no interfaces up; CLONE_NEWUSER too when not root)
``setuid``  drop to uid/gid 65534 with no supplementary groups (when root)
``no_new_privs``  PR_SET_NO_NEW_PRIVS
``landlock``  read-only access to the interpreter, site-packages, the tapas_mcp package and the
              shared-library directories in use; nothing writable; with ABI >= 4 no TCP; ABI >= 6
              no signals / abstract sockets outside the domain
``seccomp``  the filter of :mod:`tapas_mcp.planning.sandbox.seccomp` (no exec/fork/sockets/...)

Profile ``planner`` (trusted planner code on untrusted PDDL; exec allowed):
``setsid``, ``fds``, ``cwd`` (writable by the job), ``rlimits`` (CPU, CORE=0; AS only if asked),
``netns``; as root also ``pidns`` (new PID + mount namespaces: the job is pid 1 of its own
namespace, a waiter outside relays its exit status, see :func:`_enter_pidns`) and ``procfs`` (a
fresh read-only /proc that lists only the job's processes — no other process's environ is
reachable); ``setuid``, ``no_new_privs``, ``caps`` (still root when ``setuid`` was skipped: the
uid stays, every capability is dropped, bounding set included), ``landlock`` (read/exec system + Python, write only the
job dir, no device nodes) and ``seccomp`` (the planner filter: no AF_UNIX/other non-IP sockets,
no kill(1), no mount/ptrace/...). All are best effort (never required; listed in ``missing``;
``setuid`` is skipped when uid 65534 could not execute the interpreter, e.g. a pyenv under a 0700
``/root``; ``pidns``/``procfs`` are missing when not root — the user-namespace path is unchanged).

Modes: ``strict`` — any code-profile layer that fails raises :class:`LayerUnavailable`
(reported as ``errors.SandboxUnavailable``); ``best_effort`` — failures are listed in ``missing``;
``off`` — only setsid, fds, cwd and rlimits.
"""

from __future__ import annotations

import os
import resource
import sys

__all__ = ["LayerUnavailable", "apply", "readable_paths", "CODE_LAYERS", "NOBODY"]

CODE_LAYERS = ("setsid", "fds", "cwd", "rlimits", "netns", "setuid", "no_new_privs", "landlock", "seccomp")
NOBODY = 65534
CLONE_NEWNET = 0x40000000
CLONE_NEWUSER = 0x10000000
CLONE_NEWNS = 0x00020000
CLONE_NEWPID = 0x20000000
MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REC, MS_PRIVATE = 0x4000, 1 << 18
PR_SET_NO_NEW_PRIVS = 38
PR_SET_PDEATHSIG = 1


#: where the result pipe is now (apply() moves it to fd 3); read by the child even when apply() raised
current_result_fd: int | None = None


class LayerUnavailable(Exception):
    """A required layer could not be applied (strict mode)."""

    def __init__(self, layer: str, reason: str) -> None:
        super().__init__(f"sandbox layer {layer!r} is unavailable: {reason}")
        self.layer = layer
        self.reason = reason


def readable_paths() -> list[str]:
    """Directories the ``code`` profile may read: Python, site-packages, tapas_mcp, loaded libs' dirs."""
    import site

    # lazy: imported in the child while it hardens itself, before its uid changes
    import tapas_mcp

    paths = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix,
             os.path.dirname(os.path.abspath(tapas_mcp.__file__))}
    try:
        paths.update(site.getsitepackages())
    except Exception:  # pragma: no cover
        pass
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                parts = line.split(None, 5)
                if len(parts) == 6 and parts[5].startswith("/"):
                    p = parts[5].strip()
                    if p.startswith(("/etc", "/proc", "/dev", "/sys", "/tmp/tapas")) or " (deleted)" in p:
                        continue
                    paths.add(os.path.dirname(p))
    except OSError:  # pragma: no cover
        pass
    return sorted(p for p in paths if p and p != "/" and os.path.isdir(p))


def others_can_exec(path: str) -> bool:
    """True when an unprivileged uid can execute ``path`` (every parent directory o+x, file o+rx)."""
    import stat

    real = os.path.realpath(path)
    parts = real.split("/")
    try:
        for i in range(2, len(parts)):
            if not os.stat("/".join(parts[:i])).st_mode & stat.S_IXOTH:
                return False
        mode = os.stat(real).st_mode
    except OSError:
        return False
    return bool(mode & stat.S_IXOTH and mode & stat.S_IROTH)


def _enter_pidns(cwd: str, layers: list[str], missing: list[str]) -> None:
    """After ``unshare(NEWNET|NEWNS|NEWPID)``: fork the job into the new PID namespace.

    The calling process stays outside as a plain waiter: it closes every fd (the result / capture
    pipes then end with the job), waits for the child and leaves with the same exit status or
    signal; it never returns. The child is pid 1 of the new namespace: it dies with the waiter
    (PR_SET_PDEATHSIG, and the zygote's SIGKILL to the process group reaches it from the parent
    namespace; when it dies the kernel kills everything else in the namespace, setsid'ed or not),
    makes every mount private and mounts a fresh, read-only proc on /proc, so /proc lists only the
    job's own processes (Fast Downward still reads /proc/self/status). It returns into apply().
    Kernel-sent SIGXCPU is ignored by a namespace init: the job stops at the hard CPU limit (SIGKILL,
    one second later) instead of the soft one. Orphans of the job stay zombies until it ends.
    """
    import signal

    # lazy: imported in the child while it hardens itself, before its uid changes
    from tapas_mcp.planning.sandbox import _libc

    pid = os.fork()
    if pid:
        try:
            os.closerange(0, 1 << 16)
            while True:
                try:
                    _, status = os.waitpid(pid, 0)
                    break
                except InterruptedError:  # pragma: no cover
                    continue
            if os.WIFSIGNALED(status):
                sig = os.WTERMSIG(status)
                if sig not in (signal.SIGKILL, signal.SIGSTOP):
                    signal.signal(sig, signal.SIG_DFL)
                os.kill(os.getpid(), sig)
                os._exit(128 + sig)  # pragma: no cover - an uncatchable signal would not return
            os._exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 70)
        finally:
            os._exit(70)
    try:
        _libc.prctl(PR_SET_PDEATHSIG, 9)
    except OSError:  # pragma: no cover
        pass
    layers.append("pidns")
    try:
        _libc.mount(None, "/", None, MS_REC | MS_PRIVATE)
        _libc.mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC | MS_RDONLY)
        layers.append("procfs")
    except OSError:
        missing.append("procfs")
    os.chdir(cwd)


def _close_fds(keep: set[int]) -> None:
    try:
        fds = [int(x) for x in os.listdir("/proc/self/fd")]
    except OSError:
        fds = list(range(3, 1024))
    for fd in fds:
        if fd > 2 and fd not in keep:
            try:
                os.close(fd)
            except OSError:
                pass


def apply(
    *,
    profile: str,
    mode: str,
    result_fd: int,
    capture_fd: int,
    cwd: str,
    cpu_s: int,
    memory_mb: int | None,
    read_paths: list[str],
    disable: frozenset[str] = frozenset(),
) -> tuple[list[str], list[str], int]:
    """Harden the calling process. Returns ``(layers, missing, result_fd)`` (the result fd may move).

    ``disable`` (tests only) simulates unavailable layers among netns, pidns, setuid, caps, landlock, seccomp.
    """
    # imported before the uid changes: uid 65534 may not be able to read the install location
    # (a venv under a 0700 home); the zygote has imported them already, this only binds the names
    # lazy: imported in the child while it hardens itself, before its uid changes
    from tapas_mcp.planning.sandbox import _libc, landlock, seccomp

    layers: list[str] = []
    missing: list[str] = []
    code = profile == "code"
    required = code and mode == "strict"
    optional_os_layers = mode != "off"

    def failed(layer: str, exc: BaseException) -> None:
        if required:
            raise LayerUnavailable(layer, str(exc))
        missing.append(layer)

    # setsid (always)
    os.setsid()
    layers.append("setsid")
    try:
        _libc.prctl(PR_SET_PDEATHSIG, 9)  # die with the zygote
    except OSError:
        pass

    # fds: result pipe to fd 3, capture on 1 and 2, /dev/null on 0
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(capture_fd, 1)
    os.dup2(capture_fd, 2)
    if result_fd != 3:
        os.dup2(result_fd, 3)
        result_fd = 3
    global current_result_fd
    current_result_fd = 3
    os.set_inheritable(3, False)
    _close_fds({3})
    layers.append("fds")

    os.chdir(cwd)
    layers.append("cwd")

    # rlimits
    def setlim(res: int, soft: int, hard: int | None = None) -> None:
        hard = soft if hard is None else hard
        cur_soft, cur_hard = resource.getrlimit(res)
        if cur_hard != resource.RLIM_INFINITY and hard > cur_hard:
            hard = cur_hard
            soft = min(soft, hard)
        resource.setrlimit(res, (soft, hard))

    setlim(resource.RLIMIT_CPU, max(1, int(cpu_s)), max(1, int(cpu_s)) + 1)
    setlim(resource.RLIMIT_CORE, 0)
    if memory_mb:
        setlim(resource.RLIMIT_AS, int(memory_mb) * 1024 * 1024)
    if code:
        setlim(resource.RLIMIT_NOFILE, 64)
        setlim(resource.RLIMIT_FSIZE, 1 << 20)
        setlim(resource.RLIMIT_NPROC, 0)
    else:
        setlim(resource.RLIMIT_FSIZE, 1 << 30)
    layers.append("rlimits")

    if not optional_os_layers:
        return layers, missing, result_fd

    is_root = os.geteuid() == 0

    # network namespace (planner as root: together with new PID + mount namespaces, see _enter_pidns)
    pidns = False
    if not code and is_root:
        try:
            if "pidns" in disable:
                raise OSError("disabled (simulated)")
            _libc.unshare(CLONE_NEWNET | CLONE_NEWNS | CLONE_NEWPID)
            pidns = True
        except OSError:
            pass
    if pidns:
        layers.append("netns")
        _enter_pidns(cwd, layers, missing)  # returns in the new namespace's pid 1 only
    else:
        try:
            if "netns" in disable:
                raise OSError("disabled (simulated)")
            _libc.unshare(CLONE_NEWNET if is_root else CLONE_NEWUSER | CLONE_NEWNET)
            layers.append("netns")
        except OSError as exc:
            if code:
                failed("netns", exc)
            else:
                missing.append("netns")
        if not code:
            missing += ["pidns", "procfs"]

    # unprivileged uid (planners re-exec the interpreter: skip when nobody could not run it)
    if is_root and not code and not others_can_exec(sys.executable):
        missing.append("setuid")
    elif is_root:
        try:
            if "setuid" in disable:
                raise OSError("disabled (simulated)")
            os.setgroups([])
            os.setresgid(NOBODY, NOBODY, NOBODY)
            os.setresuid(NOBODY, NOBODY, NOBODY)
            layers.append("setuid")
            try:
                _libc.prctl(PR_SET_PDEATHSIG, 9)  # cleared by the credential change: set again
            except OSError:
                pass
        except OSError as exc:
            if code:
                failed("setuid", exc)
            else:
                missing.append("setuid")
    elif os.geteuid() != 0:
        layers.append("setuid")  # already unprivileged

    try:
        _libc.prctl(PR_SET_NO_NEW_PRIVS, 1)
        layers.append("no_new_privs")
    except OSError as exc:
        failed("no_new_privs", exc) if code else missing.append("no_new_privs")

    if not code and os.geteuid() == 0:
        # still root (setuid skipped): keep the uid, drop every capability (no DAC override, no
        # CAP_SYS_ADMIN/PTRACE/RAWIO/SYSLOG ...); the job dir must then belong to root
        try:
            if "caps" in disable:
                raise OSError("disabled (simulated)")
            os.chown(cwd, 0, 0)
            _libc.drop_capabilities()
            layers.append("caps")
        except OSError:
            missing.append("caps")

    if not code:
        # planner: Landlock (best effort, never required) — read/exec the system and Python, write
        # only the job's own directory (TMPDIR points there) and /dev/null; TCP stays allowed only
        # in the (empty) network namespace
        os.environ["TMPDIR"] = cwd
        import tempfile

        tempfile.tempdir = cwd
        rules = [(p, landlock.READ_EXEC) for p in read_paths]
        rules += [(p, landlock.READ_EXEC) for p in ("/usr", "/lib", "/lib64", "/bin", "/sbin",
                                                     "/opt", os.path.dirname(os.path.realpath(sys.executable)))]
        # Fast Downward needs /proc/self/status (its own pid: Landlock cannot express that, so all of
        # /proc is readable; see the known gap in docs/SANDBOX.md); /etc is not needed
        rules += [("/proc", landlock.READ)]
        rules += [("/sys/devices/system/cpu", landlock.READ), ("/sys/fs/cgroup", landlock.READ)]
        no_devices = landlock.ALL & ~(landlock.ACCESS_FS["make_char"] | landlock.ACCESS_FS["make_block"])
        rules += [(cwd, no_devices), ("/dev/null", landlock.ALL), ("/dev/urandom", landlock.READ),
                  ("/dev/random", landlock.READ), ("/dev/zero", landlock.READ)]
        try:
            if "landlock" in disable:
                raise OSError("disabled (simulated)")
            landlock.restrict(rules, net=False)
            layers.append("landlock")
        except OSError:
            missing.append("landlock")
        # seccomp last: no AF_UNIX (pathname sockets outside), no kill(1), no mount/ptrace/... (module doc)
        try:
            if "seccomp" in disable:
                raise OSError("disabled (simulated)")
            seccomp.install_filter(os.getpid(), profile="planner")
            layers.append("seccomp")
        except OSError:
            missing.append("seccomp")
        return layers, missing, result_fd

    try:
        if "landlock" in disable:
            raise OSError("disabled (simulated)")
        landlock.restrict_read_only(read_paths)
        layers.append("landlock")
    except OSError as exc:
        failed("landlock", exc)

    try:
        if "seccomp" in disable:
            raise OSError("disabled (simulated)")
        seccomp.install_filter(os.getpid())
        layers.append("seccomp")
    except OSError as exc:
        failed("seccomp", exc)
    return layers, missing, result_fd
