"""A seccomp-bpf filter assembled by hand (no libseccomp dependency), x86_64 only.

Policy for the ``code`` profile (default: allow; the Landlock/uid/netns layers cover the rest):

* wrong architecture or x32 ABI -> kill the process;
* ``execve``/``execveat``, ``fork``/``vfork``, ``clone`` without ``CLONE_THREAD`` -> EPERM;
  ``clone3`` -> ENOSYS (glibc then falls back to ``clone``, which is checked);
* ``socket``/``socketpair`` with a family other than ``AF_UNIX`` -> EPERM; and even for
  ``AF_UNIX``: no ``connect``/``bind``/``listen``/``accept``/``sendmsg``, and ``sendto`` only
  without an address — a world-writable named socket (or ``/dev/log``) is unreachable, while
  ``socketpair`` still works;
* ``kill``/``tkill``/``tgkill`` aimed at another process -> EPERM;
* ptrace, mount family, unshare/setns, bpf, keyring, perf, module loading, kexec, io_uring,
  userfaultfd, pidfd, process_vm_* and other privileged calls -> EPERM.

Policy for the ``planner`` profile (:func:`build_planner_filter`; trusted planners that exec, fork
and start threads — Fast Downward, ENHSP's JVM, Tamer, the UP validator — on untrusted PDDL, run as
root here):

* wrong architecture or x32 ABI -> kill the process;
* ``socket`` with a family other than ``AF_INET``/``AF_INET6`` -> EPERM. The job is in an empty
  network namespace, so IP sockets reach nothing, while ``AF_UNIX`` would reach every pathname socket
  on the machine (Landlock does not restrict ``connect()`` on them; docker/systemd sockets) and
  ``AF_VSOCK``/``AF_PACKET``/``AF_NETLINK`` are not needed. ``socketpair`` stays allowed (a pair
  reaches nothing outside);
* ``kill(1, ...)`` -> EPERM (in the job's PID namespace pid 1 is the job itself, which would ignore
  the signal; outside one it is the real init);
* the privileged calls a root planner must never make -> EPERM: ptrace, the mount family
  (``umount2`` would uncover the host's ``/proc`` beneath the job's own), unshare/setns, bpf,
  keyring, perf, modules, kexec, reboot, swap, clock/hostname changes, syslog, io_uring (it can
  open and connect sockets behind the filter's back), userfaultfd, handle-based opens, mknod,
  fanotify, pidfd_getfd, process_vm_*.
"""

from __future__ import annotations

import ctypes
import errno

from tapas_mcp.planning.sandbox._libc import MACHINE, SYS, prctl

__all__ = ["DENIED", "PLANNER_DENIED", "available", "build_filter", "build_planner_filter", "install_filter"]

AUDIT_ARCH_X86_64 = 0xC000003E
X32_SYSCALL_BIT = 0x40000000
CLONE_THREAD = 0x00010000
AF_UNIX = 1
AF_INET = 2
AF_INET6 = 10

RET_KILL_PROCESS = 0x80000000
RET_ERRNO = 0x00050000
RET_ALLOW = 0x7FFF0000

LD_W_ABS = 0x20
JEQ_K = 0x15
JGE_K = 0x35
JSET_K = 0x45
RET_K = 0x06

OFF_NR, OFF_ARCH, OFF_ARG0 = 0, 4, 16

PR_SET_NO_NEW_PRIVS = 38
PR_SET_SECCOMP = 22
SECCOMP_MODE_FILTER = 2

DENIED = (
    "execve", "execveat", "fork", "vfork", "ptrace", "mount", "umount2", "pivot_root", "chroot", "unshare",
    "setns", "bpf", "keyctl", "add_key", "request_key", "perf_event_open", "process_vm_readv",
    "process_vm_writev", "kexec_load", "kexec_file_load", "init_module", "finit_module", "delete_module",
    "reboot", "swapon", "swapoff", "acct", "settimeofday", "open_by_handle_at", "name_to_handle_at",
    "userfaultfd", "io_uring_setup", "io_uring_enter", "io_uring_register", "personality", "iopl", "ioperm",
    "quotactl", "mknod", "mknodat", "fanotify_init", "pidfd_open", "pidfd_send_signal", "pidfd_getfd",
    "rt_sigqueueinfo", "rt_tgsigqueueinfo", "connect", "bind", "listen", "accept", "accept4", "sendmsg",
    "sendmmsg", "open_tree", "move_mount", "fsopen", "fsconfig", "fsmount", "fspick",
)

PLANNER_DENIED = (
    "ptrace", "process_vm_readv", "process_vm_writev", "process_madvise", "mount", "umount2", "pivot_root",
    "chroot", "unshare", "setns", "open_tree", "move_mount", "fsopen", "fsconfig", "fsmount", "fspick",
    "mount_setattr", "bpf", "keyctl", "add_key", "request_key", "perf_event_open", "kexec_load",
    "kexec_file_load", "init_module", "finit_module", "delete_module", "reboot", "swapon", "swapoff", "acct",
    "settimeofday", "clock_settime", "clock_adjtime", "adjtimex", "sethostname", "setdomainname", "syslog",
    "vhangup", "open_by_handle_at", "name_to_handle_at", "userfaultfd", "io_uring_setup", "io_uring_enter",
    "io_uring_register", "iopl", "ioperm", "quotactl", "quotactl_fd", "mknod", "mknodat", "fanotify_init",
    "fanotify_mark", "pidfd_getfd",
)


class _SockFilter(ctypes.Structure):
    _fields_ = [("code", ctypes.c_ushort), ("jt", ctypes.c_ubyte), ("jf", ctypes.c_ubyte), ("k", ctypes.c_uint)]


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(_SockFilter))]


def available() -> bool:
    return MACHINE == "x86_64"


def _prologue() -> list[tuple[int, int, int, int]]:
    """Kill on a foreign architecture / the x32 ABI; leaves the syscall number loaded."""
    return [
        (LD_W_ABS, 0, 0, OFF_ARCH),
        (JEQ_K, 1, 0, AUDIT_ARCH_X86_64),
        (RET_K, 0, 0, RET_KILL_PROCESS),
        (LD_W_ABS, 0, 0, OFF_NR),
        (JGE_K, 0, 1, X32_SYSCALL_BIT),
        (RET_K, 0, 0, RET_KILL_PROCESS),
    ]


def build_planner_filter() -> list[tuple[int, int, int, int]]:
    """The ``planner`` profile's BPF program (see the module docstring) as (code, jt, jf, k) tuples."""
    eperm = RET_ERRNO | errno.EPERM
    p = _prologue()
    for name in PLANNER_DENIED:
        p += [(JEQ_K, 0, 1, SYS[name]), (RET_K, 0, 0, eperm)]
    # socket(family, ...): only AF_INET / AF_INET6 (the network namespace is empty)
    p += [(JEQ_K, 0, 5, SYS["socket"]), (LD_W_ABS, 0, 0, OFF_ARG0), (JEQ_K, 2, 0, AF_INET), (JEQ_K, 1, 0, AF_INET6),
          (RET_K, 0, 0, eperm), (RET_K, 0, 0, RET_ALLOW)]
    # kill(pid, sig): not pid 1
    p += [(JEQ_K, 0, 3, SYS["kill"]), (LD_W_ABS, 0, 0, OFF_ARG0), (JEQ_K, 0, 1, 1), (RET_K, 0, 0, eperm)]
    p.append((RET_K, 0, 0, RET_ALLOW))
    return p


def build_filter(my_pid: int) -> list[tuple[int, int, int, int]]:
    """Return the BPF program as (code, jt, jf, k) tuples. ``my_pid`` is the only signal target allowed."""
    eperm = RET_ERRNO | errno.EPERM
    p = _prologue()
    for name in DENIED:
        p += [(JEQ_K, 0, 1, SYS[name]), (RET_K, 0, 0, eperm)]
    p += [(JEQ_K, 0, 1, SYS["clone3"]), (RET_K, 0, 0, RET_ERRNO | errno.ENOSYS)]
    # clone: only threads
    p += [(JEQ_K, 0, 4, SYS["clone"]), (LD_W_ABS, 0, 0, OFF_ARG0), (JSET_K, 0, 1, CLONE_THREAD),
          (RET_K, 0, 0, RET_ALLOW), (RET_K, 0, 0, eperm)]
    # socket / socketpair: only AF_UNIX
    for name in ("socket", "socketpair"):
        p += [(JEQ_K, 0, 4, SYS[name]), (LD_W_ABS, 0, 0, OFF_ARG0), (JEQ_K, 0, 1, AF_UNIX),
              (RET_K, 0, 0, RET_ALLOW), (RET_K, 0, 0, eperm)]
    # sendto(fd, buf, len, flags, addr, addrlen): only with addr == NULL (connected sockets)
    p += [(JEQ_K, 0, 6, SYS["sendto"]), (LD_W_ABS, 0, 0, OFF_ARG0 + 32), (JEQ_K, 0, 3, 0),
          (LD_W_ABS, 0, 0, OFF_ARG0 + 36), (JEQ_K, 0, 1, 0), (RET_K, 0, 0, RET_ALLOW), (RET_K, 0, 0, eperm)]
    # kill(pid, sig): pid == me or 0 (own process group; the child is a session leader)
    p += [(JEQ_K, 0, 5, SYS["kill"]), (LD_W_ABS, 0, 0, OFF_ARG0), (JEQ_K, 2, 0, my_pid), (JEQ_K, 1, 0, 0),
          (RET_K, 0, 0, eperm), (RET_K, 0, 0, RET_ALLOW)]
    # tkill(tid, sig) / tgkill(tgid, tid, sig): first argument must be me
    for name in ("tkill", "tgkill"):
        p += [(JEQ_K, 0, 4, SYS[name]), (LD_W_ABS, 0, 0, OFF_ARG0), (JEQ_K, 0, 1, my_pid),
              (RET_K, 0, 0, RET_ALLOW), (RET_K, 0, 0, eperm)]
    p.append((RET_K, 0, 0, RET_ALLOW))
    return p


def install_filter(my_pid: int, profile: str = "code") -> None:
    """Install the ``profile``'s filter on the calling (single-threaded) process (sets no_new_privs too)."""
    if not available():
        raise OSError(f"seccomp filter is only implemented for x86_64, not {MACHINE}")
    prog = build_planner_filter() if profile == "planner" else build_filter(my_pid)
    arr = (_SockFilter * len(prog))(*[_SockFilter(*ins) for ins in prog])
    fprog = _SockFprog(len(prog), ctypes.cast(arr, ctypes.POINTER(_SockFilter)))
    prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0)
    prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, ctypes.addressof(fprog), 0, 0)
