"""AST gate for LLM-written Unified Planning code.

The gate exists to give the code's author (usually an LLM) *early, precise, actionable* feedback:
every rejection is a :class:`~tapas_mcp.results.CodeIssue` with the line, what is not allowed and a
hint of what to use instead.  **It is not the security boundary** — UP itself imports modules by
name, so a determined payload can always find a path the gate did not foresee.  The boundary is the
OS sandbox (:mod:`tapas_mcp.planning.sandbox.harden`), which runs the code even when the gate passed.

Rules (small on purpose):

* source is capped at ``max_bytes`` (UTF-8) and must parse;
* identifiers must be ASCII (Python NFKC-normalises identifiers, so ``ｅｖａｌ`` *is* ``eval``: we
  refuse the disguise outright and also check the normalised form);
* only allow-listed AST node types (no classes, decorators, lambdas, ``with``, ``global``,
  ``yield``, ``async``, ``match``, ``del``);
* imports only of :data:`ALLOWED_IMPORTS` (``unified_planning`` and its submodules included);
* no name or attribute starting with ``_``;
* no dangerous builtins (:data:`FORBIDDEN_NAMES`) and no names/attributes that reach modules, the
  OS or interpreter internals (:data:`FORBIDDEN_ATTRS`), whether as a name, an attribute or an
  imported name; ``type()`` only with one argument.
"""

from __future__ import annotations

import ast
import io
import tokenize
import unicodedata

from tapas_mcp.results import CodeIssue, Stage

__all__ = ["check_code", "ALLOWED_IMPORTS", "FORBIDDEN_NAMES", "FORBIDDEN_ATTRS", "MAX_ISSUES"]

MAX_ISSUES = 20

#: top-level modules that may be imported (``unified_planning`` includes all its submodules)
ALLOWED_IMPORTS: frozenset[str] = frozenset({"unified_planning", "fractions", "math", "itertools", "functools", "typing"})

_BUILTIN_HINTS = {
    "eval": "write the expression directly",
    "exec": "write the statements directly",
    "compile": "write the code directly",
    "open": "files are not available; put the data in the code itself",
    "input": "there is no user input; put values in the code",
    "breakpoint": "remove the debugging call",
    "getattr": "use normal attribute access (obj.name)",
    "setattr": "assign normally (obj.name = value)",
    "delattr": "do not delete attributes",
    "hasattr": "use normal attribute access",
    "globals": "use the variables directly",
    "locals": "use the variables directly",
    "vars": "use the variables directly",
    "dir": "use the documented UP API",
    "memoryview": "use lists or tuples",
    "help": "remove the call",
    "exit": "let the code finish normally",
    "quit": "let the code finish normally",
    "super": "classes are not allowed; use UP objects (UserType, Fluent, InstantaneousAction)",
    "object": "use UP objects (UserType, Fluent, InstantaneousAction)",
    "classmethod": "classes are not allowed",
    "staticmethod": "classes are not allowed",
    "property": "classes are not allowed",
    "bytearray": "use lists",
    "bytes": "use str",
}
#: builtins that may not be referenced at all
FORBIDDEN_NAMES: frozenset[str] = frozenset(_BUILTIN_HINTS)

#: identifiers (names, attributes, imported names) that reach modules, the OS or interpreter internals
FORBIDDEN_ATTRS: frozenset[str] = frozenset(
    {
        # modules and module-ish handles
        "os", "sys", "subprocess", "importlib", "builtins", "shutil", "socket", "ctypes", "pickle",
        "marshal", "io", "pathlib", "signal", "threading", "multiprocessing", "inspect", "gc",
        "tempfile", "resource", "posix", "pty", "platform", "sysconfig", "site", "codecs",
        "runpy", "pkgutil", "weakref", "asyncio", "urllib", "http", "requests",
        # process / OS functions
        "system", "popen", "Popen", "spawn", "spawnv", "execv", "execve", "execl", "fork", "forkpty",
        "getoutput", "getstatusoutput", "check_output", "check_call", "environ", "getenv", "putenv",
        "unlink", "rmdir", "rmtree", "chmod", "chown", "kill", "killpg", "listdir", "scandir",
        "import_module", "load_module", "modules", "loader",
        # UP internals that end in importlib
        "factory", "environment", "get_environment", "engines_factory", "add_engine",
        # frame / code objects, dynamic formatting
        "gi_frame", "gi_code", "cr_frame", "cr_code", "ag_frame", "ag_code", "f_back", "f_globals",
        "f_locals", "f_builtins", "f_code", "tb_frame", "tb_next", "co_code", "func_globals", "mro",
        "format", "format_map",
        # typing helpers that eval() annotation strings
        "get_type_hints", "ForwardRef", "evaluate_forward_ref", "get_annotations",
    }
)

_ALLOWED_NODES: tuple[type, ...] = (
    ast.Module, ast.Expr, ast.Assign, ast.AugAssign, ast.AnnAssign, ast.NamedExpr,
    ast.Name, ast.Load, ast.Store, ast.Constant, ast.Attribute, ast.Call, ast.keyword, ast.Starred,
    ast.BinOp, ast.UnaryOp, ast.BoolOp, ast.Compare, ast.IfExp,
    ast.Add, ast.Sub, ast.Mult, ast.Div, ast.FloorDiv, ast.Mod, ast.Pow, ast.MatMult,
    ast.LShift, ast.RShift, ast.BitOr, ast.BitXor, ast.BitAnd,
    ast.UAdd, ast.USub, ast.Not, ast.Invert, ast.And, ast.Or,
    ast.Eq, ast.NotEq, ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.Is, ast.IsNot, ast.In, ast.NotIn,
    ast.If, ast.For, ast.While, ast.Break, ast.Continue, ast.Pass, ast.Return, ast.Assert,
    ast.FunctionDef, ast.arguments, ast.arg,
    ast.List, ast.Tuple, ast.Dict, ast.Set, ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp,
    ast.comprehension, ast.Subscript, ast.Slice,
    ast.Import, ast.ImportFrom, ast.alias,
    ast.Try, ast.ExceptHandler, ast.Raise,
    ast.JoinedStr, ast.FormattedValue,
)

_NODE_HINTS = {
    "ClassDef": "define types with UserType(...) and actions with InstantaneousAction(...), not classes",
    "Lambda": "define a function with def",
    "With": "remove the with-block; files and resources are not available",
    "Global": "pass values as function arguments",
    "Nonlocal": "pass values as function arguments",
    "Yield": "build and return a list instead",
    "YieldFrom": "build and return a list instead",
    "Delete": "just stop using the variable",
    "Await": "write synchronous code",
    "AsyncFunctionDef": "write synchronous code",
    "Match": "use if/elif",
}


def _snippet(lines: list[str], lineno: int | None) -> str | None:
    if lineno is None or not (1 <= lineno <= len(lines)):
        return None
    return lines[lineno - 1].rstrip()[:300]


def check_code(code: str, stage: Stage, *, max_bytes: int = 200_000) -> list[CodeIssue]:
    """Check one code part; return the issues found (empty list: the gate passes).

    ``stage`` names the part (``domain`` / ``initial_state`` / ``goal``) and is copied into each
    issue. ``max_bytes`` is ``settings.max_code_bytes``.
    """
    issues: list[CodeIssue] = []
    lines = code.splitlines()

    def add(kind: str, message: str, node_or_line=None, hint: str | None = None, col: int | None = None) -> None:
        if isinstance(node_or_line, ast.AST):
            line, col = getattr(node_or_line, "lineno", None), getattr(node_or_line, "col_offset", None)
        else:
            line = node_or_line
        issues.append(
            CodeIssue(part=stage, kind=kind, message=message, line=line, col=col, source_line=_snippet(lines, line), hint=hint)
        )

    if not isinstance(code, str):
        add("limit", "code must be a string")
        return issues
    size = len(code.encode("utf-8", "surrogatepass"))
    if size > max_bytes:
        add("limit", f"the code is {size} bytes; at most {max_bytes} bytes are accepted per part",
            hint="split the model into domain / initial_state / goal parts, or generate objects with loops")
        return issues
    if "\x00" in code:
        add("syntax", "the code contains a NUL character", hint="remove the NUL bytes")
        return issues

    # 1. identifiers must be ASCII (fullwidth / homoglyph disguises)
    try:
        for tok in tokenize.generate_tokens(io.StringIO(code).readline):
            if tok.type == tokenize.NAME and not tok.string.isascii():
                norm = unicodedata.normalize("NFKC", tok.string)
                add("forbidden", f"non-ASCII identifier {tok.string!r} (reads as {norm!r})", tok.start[0],
                    hint="use plain ASCII letters in names", col=tok.start[1])
                if len(issues) >= MAX_ISSUES:
                    return issues
    except (tokenize.TokenError, IndentationError, SyntaxError):
        pass  # reported by ast.parse below

    # 2. syntax (ast.parse applies NFKC to identifiers, so the checks below see the normalised names)
    try:
        tree = ast.parse(code, mode="exec")
    except SyntaxError as exc:
        issues.append(
            CodeIssue(part=stage, kind="syntax", message=f"syntax error: {exc.msg}", line=exc.lineno, col=exc.offset,
                      source_line=(exc.text or "").rstrip() or _snippet(lines, exc.lineno),
                      hint="fix the Python syntax on that line")
        )
        return issues
    except (ValueError, RecursionError, MemoryError) as exc:
        add("syntax", f"the code cannot be parsed: {type(exc).__name__}", hint="simplify deeply nested expressions")
        return issues

    def check_ident(name: str, node: ast.AST, what: str) -> None:
        if name.startswith("_"):
            add("forbidden", f"{what} {name!r} starts with an underscore; private and dunder names are not allowed", node,
                hint="use only public UP API names (no leading underscore)")
        elif name in FORBIDDEN_NAMES and what == "name":
            add("forbidden", f"the builtin {name!r} is not allowed", node, hint=_BUILTIN_HINTS[name])
        elif name in FORBIDDEN_ATTRS:
            add("forbidden", f"{what} {name!r} is not allowed (it reaches modules, the OS or interpreter internals)", node,
                hint="use only the unified_planning.shortcuts API (Problem, UserType, Fluent, InstantaneousAction, Object, ...)")

    # 3. walk the tree
    try:
        nodes = list(ast.walk(tree))
    except RecursionError:
        add("limit", "the code is nested too deeply", hint="simplify deeply nested expressions")
        return issues
    for node in nodes:
        if len(issues) >= MAX_ISSUES:
            break
        if not isinstance(node, _ALLOWED_NODES):
            name = type(node).__name__
            add("forbidden", f"'{name}' statements/expressions are not allowed", node,
                hint=_NODE_HINTS.get(name, "use plain assignments, calls, loops, if and def"))
            continue
        if isinstance(node, ast.Name):
            check_ident(node.id, node, "name")
        elif isinstance(node, ast.Attribute):
            check_ident(node.attr, node, "attribute")
        elif isinstance(node, ast.arg):
            check_ident(node.arg, node, "argument")
        elif isinstance(node, ast.keyword) and node.arg is not None:
            check_ident(node.arg, node, "keyword")
        elif isinstance(node, ast.FunctionDef):
            check_ident(node.name, node, "function")
            if node.decorator_list:
                add("forbidden", "decorators are not allowed", node, hint="call the function directly")
            if node.returns is not None or any(a.annotation is not None for a in ast.walk(node.args) if isinstance(a, ast.arg)):
                pass  # annotations are walked as ordinary expressions
        elif isinstance(node, ast.ExceptHandler) and node.name:
            check_ident(node.name, node, "name")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                _check_module(alias.name, node, add)
                if alias.asname:
                    check_ident(alias.asname, node, "name")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                add("forbidden", "relative imports are not allowed", node, hint="from unified_planning.shortcuts import *")
                continue
            _check_module(node.module or "", node, add)
            for alias in node.names:
                if alias.name != "*":
                    check_ident(alias.name, node, "imported name")
                if alias.asname:
                    check_ident(alias.asname, node, "name")
        elif isinstance(node, ast.Call):
            if isinstance(node.func, ast.Name) and node.func.id == "type" and (len(node.args) != 1 or node.keywords):
                add("forbidden", "type() with more than one argument creates classes and is not allowed", node,
                    hint="use UserType('Name') for planning types")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and len(node.value) > 100_000:
            add("limit", "a string literal is longer than 100000 characters", node, hint="generate data with loops")
    # `type` referenced other than as a direct 1-arg call (aliasing it)
    called = {id(n.func) for n in nodes if isinstance(n, ast.Call)}
    for node in nodes:
        if isinstance(node, ast.Name) and node.id == "type" and id(node) not in called and len(issues) < MAX_ISSUES:
            add("forbidden", "'type' may only be called directly with one argument", node, hint="use UserType('Name')")
    issues.sort(key=lambda i: (i.line or 0, i.col or 0))
    return issues[:MAX_ISSUES]


def _check_module(module: str, node: ast.AST, add) -> None:
    parts = module.split(".")
    if parts[0] not in ALLOWED_IMPORTS:
        add("forbidden", f"importing {module!r} is not allowed", node,
            hint="only unified_planning (e.g. 'from unified_planning.shortcuts import *'), math, fractions, itertools, functools and typing may be imported")
        return
    for p in parts[1:]:
        if p.startswith("_") or p in FORBIDDEN_ATTRS:
            add("forbidden", f"importing {module!r} is not allowed (submodule {p!r})", node,
                hint="use 'from unified_planning.shortcuts import *'")
            return
