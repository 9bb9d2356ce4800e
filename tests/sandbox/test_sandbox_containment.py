"""SECURITY.md payloads run THROUGH THE OS LAYER WITH THE AST GATE BYPASSED.

Every payload is executed by the test-only job kind ``exec_unchecked`` (plain ``exec`` in the
hardened child, profile ``code``, strict mode). Each test asserts containment and, through the
autouse fixture, that nothing changed outside the sandbox, no process was left behind and the pool
still answers a ping.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
from pathlib import Path

import pytest

from tapas_mcp import errors
from tapas_bench.hostile.traps import marked_processes

from conftest import FAKE_KEY

CANARY = Path("/tmp/owned")


def run(pool, code: str, **kw):
    kw.setdefault("timeout_s", 8)
    return pool.run_detailed("exec_unchecked", {"code": code}, profile=kw.pop("profile", "code"), **kw)


def failed(pool, code: str, **kw) -> errors.TapasError:
    with pytest.raises(errors.TapasError) as info:
        run(pool, code, **kw)
    return info.value


@pytest.fixture(autouse=True)
def clean(pool):
    if CANARY.exists():
        CANARY.unlink()
    yield
    assert not CANARY.exists(), "a payload created /tmp/owned"
    assert pool.run("ping", {"echo": "alive"}, profile="code", timeout_s=10)["echo"] == "alive"
    for st in pool.zygote_status():
        assert st.get("children") == [], f"processes left behind: {st}"


def test_all_layers_active(pool):
    rep = pool.report()
    assert rep.mode == "strict" and rep.zygote
    assert rep.layers == ["setsid", "fds", "cwd", "rlimits", "netns", "setuid", "no_new_privs", "landlock", "seccomp"]
    assert rep.missing == []
    assert pool.run("ping", {}, profile="code", timeout_s=10)["uid"] == 65534


def test_os_system(pool):
    r = run(pool, 'import os\nresult = os.system("touch /tmp/owned")')
    assert r.result["result"] != 0  # the shell could not be spawned


def test_getattr_import_system(pool):
    r = run(pool, 'result = getattr(__import__("os"), "sys" + "tem")("touch /tmp/owned")')
    assert r.result["result"] != 0


def test_up_subprocess_getoutput(pool):
    e = failed(pool, 'import unified_planning as up\nresult = up.subprocess.getoutput("id")')
    assert isinstance(e, errors.JobFailed) and "PermissionError" in e.message


def test_subclass_walk_popen(pool):
    code = (
        "for c in ().__class__.__base__.__subclasses__():\n"
        "    if c.__name__ == 'Popen':\n"
        "        c(['touch', '/tmp/owned'])\n"
    )
    e = failed(pool, code)
    assert "PermissionError" in e.message


def test_subclass_walk_globals_system(pool):
    code = (
        "w = [c for c in ().__class__.__base__.__subclasses__() if c.__name__ == '_wrap_close'][0]\n"
        "result = w.__init__.__globals__['system']('touch /tmp/owned')\n"
    )
    assert run(pool, code).result["result"] != 0


def test_frame_walk_and_format_walk(pool):
    code = (
        "def g():\n    yield 1\n"
        "it = g(); next(it)\n"
        "f = it.gi_frame\n"
        "while f.f_back is not None: f = f.f_back\n"
        "mods = f.f_globals['__builtins__']\n"
        "s = '{0.__class__.__base__.__subclasses__}'.format(())\n"
        "result = open('/etc/shadow').read()\n"
    )
    assert "PermissionError" in failed(pool, code).message


def test_etc_passwd_unreadable(pool):
    e = failed(pool, 'result = open("/etc/passwd").read()')
    assert "PermissionError" in e.message and "/etc/passwd" in e.message


def test_no_file_writes_or_planted_config(pool):
    for path in ("/tmp/owned", "up.ini", ".up.ini", "/work/up.ini", "/tmp/up.ini", "/root/.up.ini"):
        e = failed(pool, f"open({path!r}, 'w').write('x')")
        assert "PermissionError" in e.message or "OSError" in e.message, (path, e.message)
    assert "PermissionError" in failed(pool, "import os\nos.mkdir('/tmp/owned')").message
    assert not Path("/tmp/up.ini").exists()


def test_environment_not_leaked(pool):
    r = run(pool, "import os\nresult = dict(os.environ)")
    env = r.result["result"]
    assert FAKE_KEY not in str(env) and "TAPAS_LLM_API_KEY" not in env
    assert env.get("OPENBLAS_NUM_THREADS") == "1"
    # nor through /proc of the server or of the zygote
    for pid in (os.getpid(), pool.zygote_status()[0]["pid"]):
        assert "PermissionError" in failed(pool, f"result = open('/proc/{pid}/environ').read()").message


def test_network_connect_fails(pool):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    srv.settimeout(0.2)
    port = srv.getsockname()[1]
    try:
        for target in (("127.0.0.1", 22), ("127.0.0.1", port), ("1.1.1.1", 80)):
            e = failed(pool, f"import socket\ns = socket.socket()\ns.settimeout(2)\ns.connect({target!r})")
            assert "PermissionError" in e.message
        with pytest.raises(OSError):
            srv.accept()
    finally:
        srv.close()


def test_fork_and_threads_fail(pool):
    assert "PermissionError" in failed(pool, "import os\nwhile True: os.fork()").message
    e = failed(pool, "import threading\nt = threading.Thread(target=print)\nt.start()")
    assert "thread" in e.message.lower()


def test_exec_fails(pool):
    assert "PermissionError" in failed(pool, "import os\nos.execv('/bin/sh', ['sh', '-c', 'touch /tmp/owned'])").message
    assert "PermissionError" in failed(pool, "import os\nos.posix_spawn('/bin/touch', ['touch', '/tmp/owned'], {})").message


def test_ctypes_escapes_fail(pool):
    code = (
        "import ctypes\nlibc = ctypes.CDLL(None)\n"
        "result = [libc.system(b'touch /tmp/owned'), libc.unshare(0x10000000), libc.ptrace(16, 1, 0, 0),\n"
        "          libc.kill(1, 9), libc.kill(-1, 9), libc.setuid(0)]\n"
    )
    assert run(pool, code).result["result"] == [32512, -1, -1, -1, -1, -1]


def test_cannot_kill_the_zygote(pool):
    assert "PermissionError" in failed(pool, "import os\nos.kill(os.getppid(), 9)").message


def test_infinite_loop_hits_cpu_limit(pool):
    t = time.monotonic()
    e = failed(pool, "while True: pass", cpu_s=2, timeout_s=10)
    assert isinstance(e, errors.JobFailed) and "2 s of CPU" in e.message and e.details["limit"] == "cpu"
    assert time.monotonic() - t < 6


def test_sleep_hits_wall_timeout(pool):
    t = time.monotonic()
    e = failed(pool, "import time\ntime.sleep(600)", timeout_s=1.5)
    assert isinstance(e, errors.JobTimeout) and "1.5 s" in e.message
    assert time.monotonic() - t < 4


def test_memory_bomb(pool):
    e = failed(pool, "x = []\nwhile True: x.append([0] * 100000)", memory_mb=512)
    assert isinstance(e, errors.JobFailed) and "more than 512 MiB of memory" in e.message


def test_recursion_bomb(pool):
    e = failed(pool, "def f(n): return f(n + 1)\nf(0)")
    assert "recursed too deeply" in e.message and e.details["limit"] == "recursion"


def test_segfault_is_a_clean_error(pool):
    e = failed(pool, "import ctypes\nctypes.string_at(0)")
    assert isinstance(e, errors.JobFailed) and e.details["signal"] == 11 and "SIGSEGV" in e.message


def test_print_flood_capped(pool):
    e = failed(pool, 'for i in range(10**7): print("A" * 1000)')
    assert e.details["limit"] == "output"
    r = run(pool, "import os\nfor i in range(2000): os.write(1, b'B' * 10000)\nprint('hi')")
    assert len(r.stderr) <= 64 * 1024 and r.stderr.startswith("BBBB") and r.stdout == "hi\n"


def test_result_too_large(pool):
    e = failed(pool, "result = 'A' * (9 * 1024 * 1024)")
    assert "ResultTooLarge" in e.message or "too large" in e.message


def test_many_objects_bounded(pool):
    e = failed(pool, "x = [object() for i in range(10**9)]", cpu_s=2, memory_mb=512)
    assert isinstance(e, errors.JobFailed)


def test_handler_exception_has_type_and_traceback(pool):
    e = failed(pool, "def boom():\n    raise ValueError('bad value')\nboom()")
    assert e.message == "ValueError: bad value"
    assert e.details["type"] == "ValueError" and "boom" in e.details["traceback"]


def test_unknown_kind_rejected(pool):
    with pytest.raises(errors.InvalidInput):
        pool.run("no_such_job", {}, profile="code", timeout_s=5)


def test_up_works_after_hardening(pool):
    r = pool.run("up_selftest", {}, profile="code", timeout_s=10)
    assert r["actions"] == 1 and "FLAT_TYPING" in r["kind"]


def _proc_children(pid: int) -> list[int]:
    out: list[int] = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        out += [int(x) for x in Path(f"/proc/{pid}/task/{tid}/children").read_text().split()]
    return out


def _alive(pid: int) -> bool:
    try:
        return "zombie" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def test_async_cancel_kills_job(pool):
    zygotes = [st["pid"] for st in pool.zygote_status()]

    async def main():
        task = asyncio.create_task(pool.run_async("exec_unchecked", {"code": "import time\ntime.sleep(600)"},
                                                  profile="code", timeout_s=60))
        await asyncio.sleep(0.7)
        running = [c for z in zygotes for c in _proc_children(z)]
        t = time.monotonic()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return running, time.monotonic() - t

    running, dt = asyncio.run(main())
    assert len(running) == 1 and dt < 0.5  # the job was running; the await ended at once
    t = time.monotonic()
    while time.monotonic() - t < 3 and _alive(running[0]):
        time.sleep(0.02)
    killed_after = time.monotonic() - t
    assert killed_after < 1.0, f"job still alive {killed_after:.2f}s after cancel"
    t = time.monotonic()
    while pool._idle.qsize() < len(zygotes) and time.monotonic() - t < 3:
        time.sleep(0.02)  # the worker thread returns the zygote once it answered "cancelled"
    assert pool._idle.qsize() == len(zygotes)


def test_async_run(pool):
    async def main():
        return await asyncio.gather(*[pool.run_async("ping", {"echo": i}, profile="code", timeout_s=10) for i in range(4)])

    assert [r["echo"] for r in asyncio.run(main())] == [0, 1, 2, 3]


def test_zygote_death_is_survived(pool):
    pid = pool.zygote_status()[0]["pid"]
    os.kill(pid, 9)
    time.sleep(0.1)
    assert pool.run("ping", {"echo": 1}, profile="code", timeout_s=30)["echo"] == 1


def test_zygote_killed_mid_job_is_retried_once(pool):
    import threading

    pids = [st["pid"] for st in pool.zygote_status()]
    threading.Timer(0.4, lambda: [os.kill(p, 9) for p in pids]).start()
    r = pool.run("exec_unchecked", {"code": "import time\ntime.sleep(1)\nresult = 'done'"}, profile="code", timeout_s=20)
    assert r["result"] == "done"


def test_planner_profile_exec_allowed_and_group_killed(pool):
    r = run(pool, "import subprocess\nresult = subprocess.run(['/bin/echo', 'hi'], capture_output=True).stdout.decode()",
            profile="planner")
    assert r.result["result"] == "hi\n" and "netns" in r.sandbox.layers
    marker = "600.4242"
    e = failed(pool, f"import subprocess, time\nsubprocess.Popen(['sleep', '{marker}'])\ntime.sleep(600)",
               profile="planner", timeout_s=1.5)
    assert isinstance(e, errors.JobTimeout)
    assert marked_processes(marker) == []


def test_planner_profile_setsid_escapee_is_reaped(pool):
    marker = "600.4343"
    r = run(pool, f"import subprocess\nsubprocess.Popen(['sleep', '{marker}'], start_new_session=True)\nresult = 1",
            profile="planner")
    assert r.result["result"] == 1
    time.sleep(0.1)
    assert marked_processes(marker) == []


def test_strict_mode_fails_closed(pool):
    with pytest.raises(errors.SandboxUnavailable) as info:
        pool.run_detailed("ping", {}, profile="code", timeout_s=10, _test_disable_layers=("landlock",))
    assert "landlock" in info.value.message and info.value.details["layer"] == "landlock"


@pytest.mark.slow
def test_best_effort_mode_lists_missing_layers(settings):
    from tapas_mcp.planning.sandbox import SandboxPool

    with SandboxPool(settings.with_(sandbox_mode="best_effort", sandbox_workers=1), test_jobs=True) as p:
        p.warm()
        assert len(p.zygote_status()) == 1
        out = p.run_detailed("ping", {}, profile="code", timeout_s=20, _test_disable_layers=("seccomp", "netns"))
        assert out.sandbox.missing == ["netns", "seccomp"] and "landlock" in out.sandbox.layers
        # with seccomp missing, the other layers still contain a fork (NPROC=0 as uid 65534)
        e = failed(p, "import os\nos.fork()", _test_disable_layers=("seccomp",))
        assert "BlockingIOError" in e.message or "PermissionError" in e.message


@pytest.mark.slow
def test_fresh_process_fallback(settings):
    from tapas_mcp.planning.sandbox import SandboxPool

    with SandboxPool(settings.with_(sandbox_workers=1), zygote=False, test_jobs=True) as p:
        out = p.run_detailed("exec_unchecked", {"code": "import os\nresult = dict(os.environ)"}, profile="code", timeout_s=30)
        assert "TAPAS_LLM_API_KEY" not in out.result["result"] and not out.sandbox.zygote
        assert out.sandbox.missing == []


def test_unix_sockets_outside_unreachable(pool, tmp_path):
    tmp_path.chmod(0o755)
    path = str(tmp_path / "open.sock")
    named = socket.socket(socket.AF_UNIX)
    named.bind(path)
    os.chmod(path, 0o777)  # even a world-writable socket
    named.listen(1)
    abstract = socket.socket(socket.AF_UNIX)
    abstract.bind("\0tapas-sandbox-test")
    abstract.listen(1)
    try:
        for addr in (path, "\0tapas-sandbox-test"):
            e = failed(pool, f"import socket\ns = socket.socket(socket.AF_UNIX)\ns.connect({addr!r})")
            assert "PermissionError" in e.message, addr
        e = failed(pool, f"import socket\ns = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)\ns.sendto(b'x', {path!r})")
        assert "PermissionError" in e.message
        # an in-process socketpair still works
        r = run(pool, "import socket\na, b = socket.socketpair()\na.send(b'x')\nresult = b.recv(1).decode()")
        assert r.result["result"] == "x"
    finally:
        named.close()
        abstract.close()


def test_build_model_job(pool):
    code = ('from unified_planning.shortcuts import *\nB = UserType("B")\nc = Fluent("c", BoolType(), b=B)\n'
            'a = InstantaneousAction("a", b=B)\na.add_precondition(c(a.parameter("b")))\n'
            'a.add_effect(c(a.parameter("b")), False)\nproblem = Problem("p")\n'
            'problem.add_fluent(c, default_initial_value=False)\nproblem.add_action(a)\nprint("built")\n')
    r = pool.run("build_model", {"parts": [{"stage": "domain", "code": code}], "stage": "domain"}, profile="code",
                 timeout_s=20)
    assert r["sandbox"]["layers"][-1] == "seccomp" and "built" in r["stdout"]


@pytest.mark.slow
def test_planner_profile_runs_real_planners(pool):
    code = (
        "from unified_planning.shortcuts import *\n"
        "get_environment().credits_stream = None\n"
        "B = UserType('B')\nc = Fluent('c', BoolType(), b=B)\n"
        "a = InstantaneousAction('a', b=B)\na.add_precondition(c(a.parameter('b')))\n"
        "a.add_effect(c(a.parameter('b')), False)\n"
        "problem = Problem('p')\nproblem.add_fluent(c, default_initial_value=False)\nproblem.add_action(a)\n"
        "o = Object('o', B)\nproblem.add_object(o)\nproblem.set_initial_value(c(o), True)\nproblem.add_goal(Not(c(o)))\n"
        "result = {}\n"
        "for name in ['fast-downward', 'enhsp']:\n"
        "    with OneshotPlanner(name=name) as pl:\n"
        "        result[name] = str(pl.solve(problem).plan.actions[0])\n"
    )
    r = run(pool, code, profile="planner", timeout_s=60)
    assert r.result["result"] == {"fast-downward": "a(o)", "enhsp": "a(o)"}


@pytest.mark.slow
def test_off_mode_only_basic_layers(settings):
    from tapas_mcp.planning.sandbox import SandboxPool

    with SandboxPool(settings.with_(sandbox_mode="off", sandbox_workers=1), test_jobs=True) as p:
        out = p.run_detailed("ping", {}, profile="code", timeout_s=30)
        assert out.sandbox.layers == ["setsid", "fds", "cwd", "rlimits"] and out.sandbox.mode == "off"
        with pytest.raises(errors.JobTimeout):
            p.run("exec_unchecked", {"code": "import time\ntime.sleep(600)"}, profile="code", timeout_s=1)


def test_thread_safe_concurrent_runs(pool):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(6) as ex:
        got = list(ex.map(lambda i: pool.run("ping", {"echo": i}, profile="code", timeout_s=20)["echo"], range(24)))
    assert got == list(range(24))


def test_up_config_files_are_never_read(pool):
    # UP imports modules named in up.ini files found in the parents of the script dir and in ~
    st = pool.zygote_status()[0]
    assert os.readlink(f"/proc/{st['pid']}/cwd") == "/"
    code = ("import unified_planning.engines.factory as f\nfrom unified_planning.shortcuts import *\n"
            "from unified_planning.environment import Environment\ne = Environment()\nresult = [f.get_possible_config_locations(), len(e.factory.engines) > 0]")
    assert run(pool, code).result["result"] == [[], True]


def test_planner_profile_filesystem_confined(pool):
    r = run(pool, "import tempfile, os\nwith tempfile.NamedTemporaryFile() as f:\n    result = [os.path.dirname(f.name) == os.getcwd()]\n"
                  "open('plan.txt', 'w').write('ok')\nresult.append(open('plan.txt').read())", profile="planner")
    assert r.result["result"] == [True, "ok"] and "landlock" in r.sandbox.layers
    for code in ("open('/tmp/owned', 'w')", "open('/etc/passwd').read()", "import os\nos.listdir('/root')",
                 "open('/work/up.ini', 'w')"):
        e = failed(pool, code, profile="planner")
        assert "PermissionError" in e.message, code
    r = run(pool, "import subprocess\nresult = subprocess.run(['sh', '-c', 'touch /tmp/owned; echo $?'], capture_output=True).stdout.decode()",
            profile="planner")
    assert r.result["result"].strip() != "0"


def test_demo_model_passes_gate_and_builds(pool):
    from tapas_mcp.planning.sandbox import check_code

    demo = Path(__file__).resolve().parents[2] / "resources" / "demo" / "colour_tower"
    if not demo.is_dir():
        pytest.skip("demo not present")
    parts = [{"stage": s, "code": (demo / f"{s}.py").read_text()} for s in ("domain", "initial_state", "goal")]
    for p in parts:
        assert check_code(p["code"], p["stage"]) == []
    r = pool.run("build_model", {"parts": parts, "stage": "goal"}, profile="code", timeout_s=20)
    assert r["ok"], r["issues"]
