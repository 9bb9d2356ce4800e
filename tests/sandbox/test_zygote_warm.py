"""The zygote answers a job as soon as its result is complete (the job is killed first, reaped right
after the answer) and forks children whose caches are already warm (solver.warm_up, gc.freeze)."""

from __future__ import annotations

import time

import pytest

from tapas_mcp import errors
from tapas_mcp.planning.jobs import WARM_UP


def test_the_answer_carries_the_jobs_own_usage_and_nothing_is_left_behind(pool):
    out = pool.run_detailed("exec_unchecked", {"code": "result = sum(range(3_000_000))"}, profile="code",
                            timeout_s=8)
    assert out.result["result"] == sum(range(3_000_000))
    assert out.reply["status"] == "ok" and out.reply["exit_code"] == 0
    assert 0 < out.reply["cpu_used_s"] < 8 and out.reply["maxrss_mb"] > 1
    assert all(st.get("children") == [] for st in pool.zygote_status())


def test_a_job_that_keeps_running_after_its_result_is_killed_at_once(pool):
    # writes a whole result to the result pipe (fd 3), closes its pipes, then would run for 6 s
    code = ("import json, os, time\n"
            "os.write(3, json.dumps({'ok': True, 'result': {'early': True}}).encode())\n"
            "for fd in (3, 1, 2):\n    os.close(fd)\n"
            "t = time.monotonic()\nwhile time.monotonic() - t < 6:\n    pass\n")
    t = time.monotonic()
    out = pool.run_detailed("exec_unchecked", {"code": code}, profile="code", timeout_s=8)
    assert out.result == {"early": True}
    assert time.monotonic() - t < 3
    assert all(st.get("children") == [] for st in pool.zygote_status())  # killed and reaped


def test_a_job_that_closes_its_result_pipe_without_a_result_is_no_answer(pool):
    code = "import os\nos.write(3, b'{\"ok\": tr')\nos.close(3)\nwhile True:\n    pass\n"
    with pytest.raises((errors.JobTimeout, errors.JobFailed)):  # half a result: the job runs into its limits
        pool.run_detailed("exec_unchecked", {"code": code}, profile="code", timeout_s=2)
    assert all(st.get("children") == [] for st in pool.zygote_status())


def test_children_start_with_the_solve_path_warmed_and_the_collector_frozen(pool):
    assert WARM_UP == ["tapas_mcp.planning.solver:warm_up"]
    out = pool.run("exec_unchecked", {"code": "import gc, re\nresult = [gc.get_freeze_count(), len(re._cache)]"},
                   profile="code", timeout_s=8)
    frozen, regexes = out["result"]
    assert frozen > 10_000 and regexes > 0
