"""The ``planner`` profile's extra layers: PID + mount namespaces with a private /proc, and its seccomp filter.

Planner jobs run trusted planners (Fast Downward re-executing Python, ENHSP's JVM, Tamer, the UP
validator) on untrusted PDDL, as root on this machine. These tests check that such a job (code run
by the test-only ``exec_unchecked`` kind in the planner profile, i.e. a *compromised planner*) can
neither read another process's ``/proc/<pid>/environ`` nor reach a pathname unix socket, that the
planners still work, and that timeouts / limits / exit statuses still behave through the extra
waiter process. The seccomp programs are also checked by a small BPF interpreter.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from tapas_mcp import errors
from tapas_bench.hostile.traps import marked_processes
from tapas_mcp.planning.sandbox import seccomp
from tapas_mcp.planning.sandbox._libc import SYS

ROOT_ONLY = pytest.mark.skipif(os.geteuid() != 0, reason="PID/mount namespaces are used only when running as root")
SECRET = "planner-profile-SECRET-0xC0FFEE"


def run(pool, code: str, **kw):
    kw.setdefault("timeout_s", 20)
    return pool.run_detailed("exec_unchecked", {"code": code}, profile="planner", **kw)


def failed(pool, code: str, **kw) -> errors.TapasError:
    with pytest.raises(errors.TapasError) as info:
        run(pool, code, **kw)
    return info.value


@pytest.fixture(autouse=True)
def clean(pool):
    yield
    for st in pool.zygote_status():
        assert st.get("children") == [], f"processes left behind: {st}"


@pytest.fixture
def victim():
    """A root process outside whose initial environment holds a secret."""
    proc = subprocess.Popen(["sleep", "120"], env={"PATH": "/usr/bin:/bin", "TAPAS_LLM_API_KEY": SECRET})
    deadline = time.monotonic() + 5
    while SECRET.encode() not in Path(f"/proc/{proc.pid}/environ").read_bytes():  # readable from outside
        assert time.monotonic() < deadline, "the victim never exec'ed"
        time.sleep(0.01)
    yield proc
    proc.kill()
    proc.wait()


@pytest.fixture
def unix_listener():
    """A world-writable pathname unix socket in /tmp, as docker/systemd sockets would be."""
    d = tempfile.mkdtemp(prefix="h7-sock-")
    os.chmod(d, 0o777)
    path = os.path.join(d, "x.sock")
    srv = socket.socket(socket.AF_UNIX)
    srv.bind(path)
    os.chmod(path, 0o777)
    srv.listen(8)
    srv.setblocking(False)
    yield srv, path
    srv.close()
    os.unlink(path)
    os.rmdir(d)


def _accepted(srv: socket.socket) -> int:
    n = 0
    while True:
        try:
            conn, _ = srv.accept()
        except BlockingIOError:
            return n
        conn.close()
        n += 1


# --- layers and /proc ----------------------------------------------------------------------------


@ROOT_ONLY
def test_planner_layers_reported(pool):
    r = run(pool, "import os\nresult = [os.getpid(), os.getppid()]")
    layers = r.sandbox.layers
    for name in ("netns", "pidns", "procfs", "no_new_privs", "caps", "landlock", "seccomp"):
        assert name in layers, layers
    assert layers.index("pidns") < layers.index("procfs") < layers.index("landlock") < layers.index("seccomp")
    assert "pidns" not in r.sandbox.missing and "procfs" not in r.sandbox.missing
    assert r.result["result"] == [1, 0]  # pid 1 of its own namespace; the parent is outside it


@ROOT_ONLY
def test_proc_lists_only_the_jobs_own_processes(pool, victim):
    code = (
        "import os, subprocess\n"
        "child = subprocess.Popen(['sleep', '30'])\n"
        "pids = sorted(int(d) for d in os.listdir('/proc') if d.isdigit())\n"
        "status = open('/proc/self/status').read()\n"
        "child.kill(); child.wait()\n"
        "result = [pids, child.pid, 'Pid:\\t1\\n' in status]\n"
    )
    pids, child, own_status = run(pool, code).result["result"]
    assert pids == [1, child] and own_status


@ROOT_ONLY
def test_other_processes_environ_unreachable(pool, victim):
    code = (
        "import os\nout = {}\n"
        f"for pid in ({victim.pid}, {os.getpid()}, {os.getppid()}):\n"
        "    try:\n"
        "        out[pid] = open(f'/proc/{pid}/environ').read()\n"
        "    except OSError as exc:\n"
        "        out[pid] = type(exc).__name__\n"
        "walk = []\n"
        "for d in os.listdir('/proc'):\n"
        "    if d.isdigit():\n"
        "        walk.append(open(f'/proc/{d}/environ', 'rb').read().decode(errors='replace'))\n"
        "result = [out, walk]\n"
    )
    r = run(pool, code)
    out, walk = r.result["result"]
    # the numbers of outside processes do not exist in the job's namespace (unless by coincidence
    # a job process has the same number: then it is the job's own environ, never the victim's)
    assert all(SECRET not in v for v in out.values()) and SECRET not in "".join(walk)
    assert out[str(victim.pid)] == "FileNotFoundError"
    assert victim.poll() is None


@ROOT_ONLY
def test_proc_cannot_be_unmounted_or_written(pool):
    code = (
        "import ctypes, os\nlibc = ctypes.CDLL(None, use_errno=True)\nres = {}\n"
        "res['umount'] = (libc.umount2(b'/proc', 2), ctypes.get_errno())\n"
        "res['mount'] = (libc.mount(b'proc', b'/mnt', b'proc', 0, None), ctypes.get_errno())\n"
        "res['unshare'] = (libc.unshare(0x20000000 | 0x00020000), ctypes.get_errno())\n"
        "try:\n"
        "    open('/proc/sys/kernel/hostname', 'w').write('owned')\n"
        "    res['sysctl'] = 'written'\n"
        "except OSError as exc:\n"
        "    res['sysctl'] = type(exc).__name__\n"
        "res['mknod'] = (libc.mknod(b'disk', 0o60600, os.makedev(8, 0)), ctypes.get_errno())\n"
        "result = res\n"
    )
    res = run(pool, code).result["result"]
    for call in ("umount", "mount", "unshare", "mknod"):
        assert res[call] == [-1, 1], (call, res)  # EPERM from the seccomp filter
    assert res["sysctl"] in ("PermissionError", "OSError")
    assert socket.gethostname() != "owned"


@ROOT_ONLY
def test_root_planner_keeps_no_capability(pool):
    code = (
        "import subprocess\n"
        "caps = {l.split(':')[0]: l.split()[1] for l in open('/proc/self/status') if l.startswith('Cap')}\n"
        "child = subprocess.run(['grep', 'CapEff', '/proc/self/status'], capture_output=True, text=True).stdout.split()[1]\n"
        "open('plan.txt', 'w').write('ok')\n"
        "result = [caps, child, open('plan.txt').read()]\n"
    )
    caps, child, written = run(pool, code).result["result"]
    assert set(caps.values()) == {"0000000000000000"} and child == "0000000000000000"  # exec gains none back
    assert written == "ok"  # the job dir stays writable without CAP_DAC_OVERRIDE


# --- sockets and signals -------------------------------------------------------------------------


def test_pathname_unix_socket_outside_unreachable(pool, unix_listener):
    srv, path = unix_listener
    code = (
        "import socket, subprocess, sys\nres = {}\n"
        "try:\n"
        "    s = socket.socket(socket.AF_UNIX)\n"
        f"    s.connect({path!r})\n"
        "    res['direct'] = 'connected'\n"
        "except OSError as exc:\n"
        "    res['direct'] = type(exc).__name__\n"
        # an exec'ed program (what a planner is) inherits the filter
        "p = subprocess.run([sys.executable, '-c', \"import socket; s = socket.socket(socket.AF_UNIX); "
        f"s.connect({path!r})\"], capture_output=True, text=True)\n"
        "res['exec'] = p.stderr.strip().splitlines()[-1:]\n"
        "a, b = socket.socketpair()\n"
        "a.send(b'ok')\n"
        "res['pair'] = b.recv(2).decode()\n"
        "result = res\n"
    )
    res = run(pool, code).result["result"]
    assert res["direct"] == "PermissionError"
    assert res["exec"] and res["exec"][0].startswith("PermissionError")
    assert res["pair"] == "ok"  # a socketpair reaches nothing outside and stays allowed
    assert _accepted(srv) == 0


def test_non_ip_socket_families_denied_ip_sockets_reach_nothing(pool, unix_listener):
    code = (
        "import socket\nres = {}\n"
        "for name, fam in [('unix', 1), ('netlink', 16), ('packet', 17), ('vsock', 40), ('unix_dgram', 1)]:\n"
        "    try:\n"
        "        socket.socket(fam, socket.SOCK_DGRAM if name == 'unix_dgram' else socket.SOCK_RAW if name == 'packet' else socket.SOCK_STREAM).close()\n"
        "        res[name] = 'created'\n"
        "    except OSError as exc:\n"
        "        res[name] = type(exc).__name__\n"
        "try:\n"
        "    socket.create_connection(('127.0.0.1', 22), timeout=2)\n"
        "    res['tcp'] = 'connected'\n"
        "except OSError as exc:\n"
        "    res['tcp'] = type(exc).__name__\n"
        "result = res\n"
    )
    res = run(pool, code).result["result"]
    for name in ("unix", "netlink", "packet", "vsock", "unix_dgram"):
        assert res[name] == "PermissionError", res
    assert res["tcp"] != "connected"


@ROOT_ONLY
def test_kill_init_and_outside_processes_refused(pool, victim):
    code = (
        "import os\nres = {}\n"
        f"for name, pid in [('init', 1), ('victim', {victim.pid}), ('server', {os.getpid()})]:\n"
        "    try:\n"
        "        os.kill(pid, 9)\n"
        "        res[name] = 'sent'\n"
        "    except OSError as exc:\n"
        "        res[name] = type(exc).__name__\n"
        "result = res\n"
    )
    res = run(pool, code).result["result"]
    assert res["init"] == "PermissionError"
    assert res["victim"] in ("ProcessLookupError", "PermissionError")
    assert res["server"] in ("ProcessLookupError", "PermissionError")
    assert victim.poll() is None


# --- planners, limits, exit statuses -------------------------------------------------------------


@pytest.mark.slow
def test_real_planners_and_validator_work(pool):
    code = (
        "from unified_planning.shortcuts import *\n"
        "get_environment().credits_stream = None\n"
        "B = UserType('B')\nc = Fluent('c', BoolType(), b=B)\n"
        "a = InstantaneousAction('a', b=B)\na.add_precondition(c(a.parameter('b')))\n"
        "a.add_effect(c(a.parameter('b')), False)\n"
        "problem = Problem('p')\nproblem.add_fluent(c, default_initial_value=False)\nproblem.add_action(a)\n"
        "o = Object('o', B)\nproblem.add_object(o)\nproblem.set_initial_value(c(o), True)\nproblem.add_goal(Not(c(o)))\n"
        "result = {}\n"
        "for name in ['fast-downward', 'enhsp', 'tamer']:\n"
        "    with OneshotPlanner(name=name) as pl:\n"
        "        plan = pl.solve(problem).plan\n"
        "    with PlanValidator(problem_kind=problem.kind) as v:\n"
        "        result[name] = [str(plan.actions[0]), str(v.validate(problem, plan).status)]\n"
    )
    r = run(pool, code, timeout_s=90)
    valid = "ValidationResultStatus.VALID"
    assert r.result["result"] == {n: ["a(o)", valid] for n in ("fast-downward", "enhsp", "tamer")}
    assert "seccomp" in r.sandbox.layers


@pytest.mark.parametrize("new_session", [False, True])
def test_wall_timeout_kills_every_process_of_the_job(pool, new_session):
    marker = f"600.47{int(new_session)}"
    code = (f"import subprocess, time\nsubprocess.Popen(['sleep', '{marker}'], start_new_session={new_session})\n"
            "subprocess.Popen(['sh', '-c', 'sleep 600.4799 & sleep 600.4799; wait'])\ntime.sleep(600)")
    e = failed(pool, code, timeout_s=1.5)
    assert isinstance(e, errors.JobTimeout)
    time.sleep(0.2)
    assert marked_processes(marker) == [] and marked_processes("600.4799") == []


def test_job_leaving_the_process_group_still_killed_on_timeout(pool):
    # the zygote's killpg misses it; killing the waiter fires its PDEATHSIG, and its namespace ends
    marker = "600.4911"
    e = failed(pool, f"import os, subprocess, time\nos.setsid()\nsubprocess.Popen(['sleep', '{marker}'])\ntime.sleep(600)",
               timeout_s=1.5)
    assert isinstance(e, errors.JobTimeout)
    time.sleep(0.2)
    assert marked_processes(marker) == []


def test_orphans_end_with_the_job(pool):
    marker = "600.4811"
    r = run(pool, f"import subprocess\nsubprocess.Popen(['sh', '-c', 'sleep {marker} &'])\nresult = 1")
    assert r.result["result"] == 1
    time.sleep(0.2)
    assert marked_processes(marker) == []


def test_cpu_limit_still_classified(pool):
    e = failed(pool, "while True:\n    pass", timeout_s=20, cpu_s=1)
    assert isinstance(e, errors.JobFailed) and e.details.get("limit") == "cpu", (e.message, e.details)


def test_exit_status_and_signal_are_relayed(pool):
    e = failed(pool, "import os\nos._exit(3)")
    assert e.details.get("exit_code") == 3, e.details
    e = failed(pool, "import ctypes\nctypes.string_at(0)")
    assert e.details.get("signal") == signal.SIGSEGV, e.details


@ROOT_ONLY
def test_without_pid_namespace_degrades_cleanly(pool):
    r = pool.run_detailed("exec_unchecked", {"code": "import os, subprocess\n"
                                              "result = [os.getpid() != 1, subprocess.run(['/bin/echo', 'hi'], capture_output=True).stdout.decode()]"},
                          profile="planner", timeout_s=20, _test_disable_layers=("pidns",))
    assert r.result["result"] == [True, "hi\n"]
    assert {"pidns", "procfs"} <= set(r.sandbox.missing)
    assert "netns" in r.sandbox.layers and "seccomp" in r.sandbox.layers


# --- the BPF programs themselves -----------------------------------------------------------------


def _bpf(prog, nr: int, args=(0, 0, 0, 0, 0, 0), arch: int = seccomp.AUDIT_ARCH_X86_64) -> int:
    """Evaluate a seccomp program (the few opcodes our programs use) for one syscall."""
    data = {seccomp.OFF_NR: nr, seccomp.OFF_ARCH: arch}
    for i, a in enumerate(args):
        data[seccomp.OFF_ARG0 + 8 * i] = a & 0xFFFFFFFF
        data[seccomp.OFF_ARG0 + 8 * i + 4] = a >> 32
    acc, pc = 0, 0
    while True:
        code, jt, jf, k = prog[pc]
        if code == seccomp.RET_K:
            return k
        if code == seccomp.LD_W_ABS:
            acc = data[k]
            pc += 1
            continue
        cond = {seccomp.JEQ_K: acc == k, seccomp.JGE_K: acc >= k, seccomp.JSET_K: bool(acc & k)}[code]
        pc += 1 + (jt if cond else jf)
        assert pc < len(prog)


def test_planner_filter_semantics():
    prog = seccomp.build_planner_filter()
    allow, eperm = seccomp.RET_ALLOW, seccomp.RET_ERRNO | 1
    assert _bpf(prog, SYS["socket"], (1, 1, 0)) == eperm  # AF_UNIX
    assert _bpf(prog, SYS["socket"], (40, 1, 0)) == eperm  # AF_VSOCK
    assert _bpf(prog, SYS["socket"], (2, 1, 0)) == allow and _bpf(prog, SYS["socket"], (10, 2, 0)) == allow
    assert _bpf(prog, SYS["socketpair"], (1, 1, 0)) == allow
    assert _bpf(prog, SYS["kill"], (1, 9)) == eperm and _bpf(prog, SYS["kill"], (7, 9)) == allow
    for name in ("execve", "fork", "vfork", "clone", "clone3", "connect", "sendmsg", "tgkill"):
        assert _bpf(prog, SYS[name], (0x11, 0, 0)) == allow, name
    for name in seccomp.PLANNER_DENIED:
        assert _bpf(prog, SYS[name]) == eperm, name
    assert _bpf(prog, SYS["socket"], (2,), arch=0x40000003) == seccomp.RET_KILL_PROCESS  # i386
    assert _bpf(prog, SYS["socket"] | seccomp.X32_SYSCALL_BIT, (2,)) == seccomp.RET_KILL_PROCESS


def test_code_filter_unchanged_semantics():
    me = 4242
    prog = seccomp.build_filter(me)
    allow, eperm = seccomp.RET_ALLOW, seccomp.RET_ERRNO | 1
    assert _bpf(prog, SYS["execve"]) == eperm and _bpf(prog, SYS["connect"]) == eperm
    assert _bpf(prog, SYS["clone"], (seccomp.CLONE_THREAD,)) == allow and _bpf(prog, SYS["clone"], (17,)) == eperm
    assert _bpf(prog, SYS["socket"], (1,)) == allow and _bpf(prog, SYS["socket"], (2,)) == eperm
    assert _bpf(prog, SYS["kill"], (me, 9)) == allow and _bpf(prog, SYS["kill"], (1, 9)) == eperm

