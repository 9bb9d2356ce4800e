"""Property-based fuzzing of every MCP tool the server lists (hypothesis), in-process and over stdio.

Arguments are drawn from each tool's own input schema: mostly the right type with hostile content
(random Unicode incl. lone surrogates, NUL, bidi controls, combining marks; oversized texts; huge
and non-finite numbers; PDDL / UP code shaped strings; real and fake workspace ids), sometimes the
wrong type, deeply nested JSON, missing required or extra arguments. Every call must answer a valid
result or ``isError`` with the project's ToolError shape (never ``internal_error``, never a
traceback); the server keeps answering; afterwards the workspace database passes
:func:`tapas_bench.hostile.fuzz.workspace_integrity`. CI: derandomized, bounded example counts.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import anyio
import pytest
from anyio.from_thread import start_blocking_portal
from hypothesis import HealthCheck, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from mcp import Client

from tapas_bench.hostile.corpus import FAKE_KEY, FAKE_SECRET
from tapas_bench.hostile.fuzz import _UNICODE_NASTY, check_tool_result, fuzz_stdio, workspace_integrity
from tapas_bench.hostile.traps import secret_env
from tapas_mcp.config import load_settings
from tapas_mcp.server import build_server

DEMO = Path(__file__).resolve().parents[2] / "resources" / "demo" / "colour_tower"
BW_DOMAIN = """(define (domain bw) (:requirements :strips)
  (:predicates (on ?x ?y) (ontable ?x) (clear ?x) (handempty) (holding ?x))
  (:action pick-up :parameters (?x) :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action stack :parameters (?x ?y) :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y))))"""
BW_PROBLEM = """(define (problem p) (:domain bw) (:objects a b)
  (:init (ontable a) (ontable b) (clear a) (clear b) (handempty)) (:goal (on a b)))"""

EXAMPLES_PER_TOOL = 25
HYPOTHESIS = hsettings(max_examples=EXAMPLES_PER_TOOL, deadline=None, derandomize=True, database=None,
                       suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                              HealthCheck.function_scoped_fixture, HealthCheck.filter_too_much])


def _list_tools() -> list[dict]:
    """The tools as the server lists them (tools/list), at collection time: new tools are fuzzed too."""

    async def main(home: str):
        s = load_settings(env={}, home=home, sandbox_workers=1)
        async with Client(build_server(s)) as c:
            return [{"name": t.name, "schema": t.input_schema} for t in (await c.list_tools()).tools]

    with tempfile.TemporaryDirectory(prefix="tapas-fuzz-list-") as home:
        return anyio.run(main, home)


TOOLS = _list_tools()


# ------------------------------------------------------------------------------------------ strategies

nasty_char = st.one_of(st.characters(), st.characters(categories=["Cs", "Cc", "Cf", "Mn", "Zl", "Zp"]),
                       st.sampled_from(_UNICODE_NASTY))
nasty_text = st.one_of(
    st.lists(nasty_char, max_size=40).map("".join),
    st.text(max_size=60),
    st.builds(lambda a, b, n: a + b * n, st.sampled_from(["", "(define (domain d)", "problem = Problem('p')\n", "ws-"]),
              st.sampled_from(["x", "(", ")", "\x00", "\ud800", "é", "\u202e", "a "]),
              st.sampled_from([1, 100, 5000, 70_000])),
)
huge_int = st.one_of(st.integers(), st.sampled_from([2**31, 2**63, -(2**63) - 1, 10**40, -(10**300), 2**1000]))
any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([math.nan, math.inf, -math.inf,
                                                                                       1e308, 5e-324, -0.0]))
# keys: no lone surrogates in-process (the MCP client cannot serialise them; stdio covers them)
safe_key = st.one_of(st.text(max_size=10).filter(lambda k: not any(0xD800 <= ord(c) <= 0xDFFF for c in k)),
                     st.sampled_from(["__class__", "workspace", "k" * 300, "\x00", "\u202e"]))
scalar = st.one_of(st.none(), st.booleans(), huge_int, any_float, nasty_text)
json_value = st.recursive(scalar, lambda kids: st.lists(kids, max_size=3) | st.dictionaries(safe_key, kids, max_size=3),
                          max_leaves=8)


def _nest(depth: int):
    v: object = 0
    for _ in range(depth):
        v = [v]
    return v


deep = st.integers(min_value=20, max_value=150).map(_nest)  # the MCP client refuses to serialise ~250+ levels
hostile = st.one_of(json_value, deep)


DEMO_CODE = {p: (DEMO / f"{p}.py").read_text() for p in ("domain", "initial_state", "goal")}
SNIPPETS = ["\x00", "\ud800", "\ufeff", "\u202e", "(", ")", "))))", "(((((", "\n", "import os\n", "__class__",
            "1e999", "99999999999999999999999999", "-0", "?x", ";", "é\u0301", "\\", "'", '"', "\t" * 50, "(:objects " +
            " ".join(f"o{i}" for i in range(300)) + ")", "(and " * 60, "\uff45\uff56\uff41\uff4c(1)"]


def _mutate(base: str, at: float, snippet: str, mode: int) -> str:
    i = int(at * len(base))
    if mode == 0:
        return base[:i] + snippet + base[i:]
    if mode == 1:
        return base[:i]  # truncated
    if mode == 2:
        return base[:i] + snippet + base[i + len(snippet):]
    return snippet * 1000 + base


def shaped(bases: list[str]):
    """A valid-looking text (PDDL, UP code, a plan) with one hostile edit."""
    return st.builds(_mutate, st.sampled_from(bases), st.floats(0, 1), st.sampled_from(SNIPPETS), st.integers(0, 3))


PDDL_TEXTS = shaped([BW_DOMAIN, BW_PROBLEM])
CODE_TEXTS = shaped(list(DEMO_CODE.values()) + ["problem = Problem('p')\n", "x = 1\n"])
PLAN_TEXTS = shaped(["(pick-up a)\n(stack a b)\n", "pick_up(red_block)\nstack(red_block, blue_block)\n"])


def _for_name(name: str, workspaces: list[str]):
    if "pddl" in name:
        return st.one_of(PDDL_TEXTS, PDDL_TEXTS, nasty_text)
    if name == "code":
        return st.one_of(CODE_TEXTS, CODE_TEXTS, nasty_text)
    if name == "plan":
        return st.one_of(PLAN_TEXTS, nasty_text)
    if name == "workspace":
        return st.one_of(st.sampled_from(workspaces), st.sampled_from(workspaces), nasty_text,
                         st.sampled_from(["ws-aaaaaaaaaaaaaaaa", "../../etc/passwd", "ws-%2e%2e%2f", "ws-\x00"]))
    if name in ("skill", "action_name"):
        return st.one_of(st.sampled_from(["pick", "place", "walk_to", "open", "close", "stack", "grab"]), nasty_text)
    return None


def typed(spec: dict, workspaces: list[str], name: str = ""):
    """The right JSON type for ``spec`` with hostile content (or a plausible value)."""
    options = spec.get("anyOf") or [spec]
    strategies = []
    for o in options:
        t = o.get("type")
        if "enum" in o:
            strategies.append(st.sampled_from(o["enum"]))
        elif t == "string":
            n = o.get("maxLength", 100)
            special = _for_name(name, workspaces)
            other = st.one_of(nasty_text, st.sampled_from(["", "x" * n, "x" * (n + 1)] + workspaces))
            strategies.append(_weighted((3, special), (1, other)) if special is not None else other)
        elif t == "integer":
            lo, hi = o.get("minimum"), o.get("maximum")
            strategies.append(_weighted((1, huge_int), (3, st.integers(lo if lo is not None else -10,
                                                                        hi if hi is not None else 10)),
                                        (1, st.sampled_from([v for v in (lo, hi, 0, -1) if v is not None]
                                                            + ([lo - 1] if lo is not None else [])))))
        elif t == "number":
            strategies.append(_weighted((1, any_float), (2, st.sampled_from([0.001, 1.0, 5.0, 3600.0, 3600.5]))))
        elif t == "boolean":
            strategies.append(st.booleans())
        elif t == "object":
            strategies.append(st.dictionaries(safe_key, json_value, max_size=4))
        elif t == "array":
            strategies.append(st.lists(json_value, max_size=4))
        elif t == "null":
            strategies.append(st.none())
    return st.one_of(strategies) if strategies else hostile


def arguments(schema: dict, workspaces: list[str]):
    """Mostly the right types with hostile content; sometimes any JSON, missing required, extra args."""
    props = schema.get("properties", {})
    required = [p for p in schema.get("required", []) if p in props]
    per_prop = {name: _weighted((6, typed(spec, workspaces, name)), (1, hostile)) for name, spec in props.items()}
    full = st.fixed_dictionaries({k: per_prop[k] for k in required},
                                 optional={k: v for k, v in per_prop.items() if k not in required})
    anything = st.fixed_dictionaries({}, optional=per_prop)  # required ones often missing
    extra = st.dictionaries(safe_key, json_value, min_size=1, max_size=2)
    return _weighted((8, full), (1, anything), (1, st.builds(lambda a, e: {**e, **a}, full, extra)))


def _weighted(*options):
    """one_of with weights (hypothesis' one_of draws branches uniformly and merges equal ones)."""
    table = [s for w, s in options for _ in range(w)]
    return st.integers(0, len(table) - 1).flatmap(lambda i: table[i])


# ------------------------------------------------------------------------------------------ server


class _Server:
    """A real in-process server + mcp Client, driven from sync hypothesis tests through a portal."""

    def __init__(self, portal, client, settings):
        self.portal, self.client, self.settings = portal, client, settings
        self.calls = 0

    def call(self, name: str, args: dict, timeout_s: float = 120):
        async def go():
            with anyio.fail_after(timeout_s):
                return await self.client.call_tool(name, args)

        self.calls += 1
        return self.portal.call(go)


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    settings = load_settings(env={}, home=str(tmp_path_factory.mktemp("fuzz") / "home"), sandbox_workers=1)
    with secret_env(), start_blocking_portal("asyncio") as portal:
        with portal.wrap_async_context_manager(Client(build_server(settings))) as client:
            s = _Server(portal, client, settings)
            code = DEMO_CODE
            ws = _data(s.call("generate_domain", {"code": code["domain"]}))["workspace"]
            s.call("generate_initial_state", {"workspace": ws, "code": code["initial_state"]})
            s.call("generate_goal", {"workspace": ws, "code": code["goal"]})
            pd = _data(s.call("load_pddl", {"domain_pddl": BW_DOMAIN, "problem_pddl": BW_PROBLEM}))["workspace"]
            s.workspaces = [ws, pd]
            # delete_workspace is fuzzed with workspaces of its own (the others must stay intact)
            s.decoys = [_data(s.call("load_pddl", {"domain_pddl": BW_DOMAIN}))["workspace"] for _ in range(3)]
            yield s


def _data(res) -> dict:
    return res.structured_content if res.structured_content is not None else json.loads(res.content[0].text)


def _no_secret(res) -> None:
    text = "".join(getattr(c, "text", "") or "" for c in res.content)
    assert FAKE_KEY not in text and FAKE_SECRET not in text


def test_every_listed_tool_is_fuzzed():
    names = {t["name"] for t in TOOLS}
    assert len(names) >= 18 and {"solve", "generate_domain", "load_pddl", "store_memory", "execute_skill"} <= names


def _fuzz(srv, tool: dict, examples: int = EXAMPLES_PER_TOOL) -> None:
    """``examples`` hostile calls of ``tool``: each answers a valid result or the ToolError shape."""

    @hsettings(HYPOTHESIS, max_examples=examples)
    @given(data=st.data())
    def run(data):
        ids = srv.decoys if tool["name"] == "delete_workspace" else srv.workspaces
        args = data.draw(arguments(tool["schema"], ids), label="arguments")
        res = srv.call(tool["name"], args)
        problem = check_tool_result(res)
        assert problem is None, f"{tool['name']}({json.dumps(args, default=repr)[:400]}): {problem}"
        _no_secret(res)

    run()


@pytest.mark.parametrize("tool", TOOLS, ids=[t["name"] for t in TOOLS])
def test_fuzz_tool(srv, tool):
    _fuzz(srv, tool)
    # the server still answers a well-formed call
    assert check_tool_result(srv.call("get_workspace", {"workspace": srv.workspaces[1]})) is None


RESOURCE_NAMES = ["domain.py", "initial_state.py", "goal.py", "domain.pddl", "problem.pddl", "plan", "history", "calls"]
segment = st.one_of(nasty_text.filter(lambda t: "\ud800" not in t), st.sampled_from(
    ["..", "%2e%2e", "%2e%2e%2f", "%00", "..%2f..%2fetc%2fpasswd", "/etc/passwd", "ws-aaaaaaaaaaaaaaaa", "a" * 5000]))


@HYPOTHESIS
@given(data=st.data())
def test_fuzz_resource_uris(srv, data):
    """Resource reads with hostile workspace ids and names: content of that workspace or a JSON-RPC
    error - never a file from outside, never a traceback - and the server keeps answering."""
    from mcp.shared.exceptions import MCPError

    ws = data.draw(st.one_of(st.sampled_from(srv.workspaces), segment), label="workspace")
    name = data.draw(st.one_of(st.sampled_from(RESOURCE_NAMES), segment), label="name")
    prefix = data.draw(st.sampled_from(["tapas://workspaces/", "tapas://examples/", "tapas://", "file:///"]))
    uri = prefix + (f"{ws}/{name}" if prefix == "tapas://workspaces/" else name)

    async def go():
        with anyio.fail_after(60):
            return await srv.client.read_resource(uri)

    try:
        text = "".join(getattr(c, "text", "") or "" for c in srv.portal.call(go).contents)
        assert ws in srv.workspaces or prefix == "tapas://examples/", uri  # only real workspaces have content
    except MCPError as exc:
        text = str(exc)
    assert "root:x:0:0" not in text and "Traceback" not in text and FAKE_KEY not in text


def test_server_answers_and_workspaces_intact_after_fuzzing(srv):
    """A hostile round over every tool of its own (whatever ran before), then the server still solves
    and the database is intact."""
    before = srv.calls
    for tool in TOOLS:
        _fuzz(srv, tool, examples=2)
    assert srv.calls - before >= len(TOOLS) * 2
    res = srv.call("solve", {"workspace": srv.workspaces[1], "planner": "fast-downward"})
    assert not res.is_error and _data(res)["result"]["status"] == "solved"
    res = srv.call("solve", {"workspace": srv.workspaces[0]})
    assert not res.is_error and _data(res)["result"]["validation"]["valid"] is True
    assert workspace_integrity(srv.settings.db_path) == []
    listed = {w["id"] for w in json.loads(srv.portal.call(srv.client.read_resource, "tapas://workspaces").contents[0].text)}
    assert set(srv.workspaces) <= listed  # the fuzzed deletes got only their decoys


def test_integrity_check_detects_tampering(tmp_path):
    """workspace_integrity is not vacuous: a changed text without a new digest is reported."""
    import sqlite3

    from tapas_mcp.workspaces import WorkspaceStore

    db = tmp_path / "w.sqlite3"
    store = WorkspaceStore(db)
    ws = store.create().id
    store.commit(ws, "domain_pddl", BW_DOMAIN, author="t", reason="r")
    store.commit(ws, "domain_pddl", BW_DOMAIN + " ", author="t", reason="r")
    store.close()
    assert workspace_integrity(db) == []
    conn = sqlite3.connect(db)
    conn.execute("UPDATE artifacts SET text = text || 'x' WHERE version = 2")
    conn.commit()
    conn.close()
    assert any("sha256 mismatch" in p for p in workspace_integrity(db))


@pytest.fixture(scope="module")
def stdio_run(tmp_path_factory):
    """One real ``python -m tapas_mcp`` over stdio: random tool calls as raw JSON-RPC lines (NaN /
    Infinity literals, lone-surrogate escapes, 100k-deep nesting, non-JSON lines), then a probe with
    a lone surrogate; fake secrets in the server's own environment."""
    home = tmp_path_factory.mktemp("fuzz-stdio") / "home"
    out = fuzz_stdio(STDIO_CASES, seed=7, home=home, lone_wait_s=1.0, probe_lone_surrogate=True)
    out["home"] = home
    return out


STDIO_CASES = 24


def test_fuzz_over_real_stdio(stdio_run):
    out = stdio_run
    assert out["bad"] == [], out["bad"]
    assert out["alive_after"] and not out["traceback_on_stdout"] and out["exit_code"] == 0
    assert out["leaks"] == []  # neither on stdout nor in the server's stderr log
    assert out["cases"] == STDIO_CASES
    assert workspace_integrity(out["home"] / "workspaces.sqlite3") == []


def test_stdio_answers_a_request_with_a_lone_surrogate(stdio_run):
    # a lone-surrogate escape ('\\ud800') is valid JSON text but fails pydantic's decoding; mcp >= 2.3's
    # stdio transport answers such a request with a parse error carrying its id (it used to drop it)
    assert stdio_run["alive_after"]
    assert stdio_run["lone_surrogate_answered"]
