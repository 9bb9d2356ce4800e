"""Landlock (Linux >= 5.13) via raw syscalls: read-only access to a few directories, nothing writable.

With ABI >= 4 TCP bind/connect are handled (denied) too, and with ABI >= 6 the domain is scoped:
no signals to processes outside it, no connecting to abstract UNIX sockets outside it.
"""

from __future__ import annotations

import ctypes
import os

from tapas_mcp.planning.sandbox._libc import SYS, syscall

__all__ = ["abi_version", "restrict", "restrict_read_only", "READ", "READ_EXEC", "ALL"]

ACCESS_FS = {
    "execute": 1 << 0, "write_file": 1 << 1, "read_file": 1 << 2, "read_dir": 1 << 3, "remove_dir": 1 << 4,
    "remove_file": 1 << 5, "make_char": 1 << 6, "make_dir": 1 << 7, "make_reg": 1 << 8, "make_sock": 1 << 9,
    "make_fifo": 1 << 10, "make_block": 1 << 11, "make_sym": 1 << 12, "refer": 1 << 13, "truncate": 1 << 14,
    "ioctl_dev": 1 << 15,
}
ACCESS_NET_BIND_TCP, ACCESS_NET_CONNECT_TCP = 1, 2
SCOPE_ABSTRACT_UNIX_SOCKET, SCOPE_SIGNAL = 1, 2
CREATE_RULESET_VERSION = 1
RULE_PATH_BENEATH = 1
O_PATH = getattr(os, "O_PATH", 0o10000000)


class _RulesetAttr(ctypes.Structure):
    _fields_ = [("handled_access_fs", ctypes.c_uint64), ("handled_access_net", ctypes.c_uint64), ("scoped", ctypes.c_uint64)]


class _PathBeneathAttr(ctypes.Structure):
    _pack_ = 1
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


def abi_version() -> int:
    """Landlock ABI version (0 if unsupported or disabled)."""
    try:
        return syscall(SYS["landlock_create_ruleset"], None, ctypes.c_size_t(0), ctypes.c_uint32(CREATE_RULESET_VERSION))
    except OSError:
        return 0


def _handled_fs(abi: int) -> int:
    mask = (1 << 13) - 1
    if abi >= 2:
        mask |= ACCESS_FS["refer"]
    if abi >= 3:
        mask |= ACCESS_FS["truncate"]
    if abi >= 5:
        mask |= ACCESS_FS["ioctl_dev"]
    return mask


READ = ACCESS_FS["read_file"] | ACCESS_FS["read_dir"]
READ_EXEC = READ | ACCESS_FS["execute"]
ALL = (1 << 16) - 1


def restrict_read_only(paths: list[str], *, abi: int | None = None) -> list[str]:
    """Restrict the calling process: read files/dirs only under ``paths``; nothing else.

    Returns the feature names applied (e.g. ``["fs", "net", "scope"]``). Raises OSError when
    Landlock is unavailable. Needs ``PR_SET_NO_NEW_PRIVS`` first (or CAP_SYS_ADMIN).
    """
    return restrict([(p, READ) for p in paths], abi=abi)


def restrict(rules: list[tuple[str, int]], *, abi: int | None = None, net: bool = True) -> list[str]:
    """Restrict the calling process to ``rules`` = [(path, access bits)]; everything else denied.

    Access bits a kernel's ABI does not know are dropped. Paths that do not exist are skipped.
    ``net``: also deny TCP bind/connect (ABI >= 4). Signals/abstract sockets are scoped (ABI >= 6).
    """
    abi = abi_version() if abi is None else abi
    if abi < 1:
        raise OSError("Landlock is not supported by this kernel")
    handled = _handled_fs(abi)
    attr = _RulesetAttr(handled, 0, 0)
    size = 8
    applied = ["fs"]
    if abi >= 4:
        size = 16
        if net:
            attr.handled_access_net = ACCESS_NET_BIND_TCP | ACCESS_NET_CONNECT_TCP
            applied.append("net")
    if abi >= 6:
        attr.scoped = SCOPE_ABSTRACT_UNIX_SOCKET | SCOPE_SIGNAL
        size = 24
        applied.append("scope")
    rfd = syscall(SYS["landlock_create_ruleset"], ctypes.byref(attr), ctypes.c_size_t(size), ctypes.c_uint32(0))
    file_bits = (ACCESS_FS["execute"] | ACCESS_FS["write_file"] | ACCESS_FS["read_file"] | ACCESS_FS["truncate"]
                 | ACCESS_FS["ioctl_dev"])
    try:
        for path, access in rules:
            try:
                fd = os.open(path, O_PATH | os.O_CLOEXEC)
            except OSError:
                continue
            try:
                allowed = access & handled
                if not os.path.isdir(path):
                    allowed &= file_bits
                if not allowed:
                    continue
                rule = _PathBeneathAttr(allowed, fd)
                syscall(SYS["landlock_add_rule"], ctypes.c_int(rfd), ctypes.c_int(RULE_PATH_BENEATH), ctypes.byref(rule), ctypes.c_uint32(0))
            finally:
                os.close(fd)
        syscall(SYS["landlock_restrict_self"], ctypes.c_int(rfd), ctypes.c_uint32(0))
    finally:
        os.close(rfd)
    return applied
