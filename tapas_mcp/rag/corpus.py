"""The retrieval corpus: UP API passages from the *installed* package plus the project cookbook.

Nothing of UP's documentation is copied into the repository. :func:`api_passages` introspects
the installed ``unified_planning`` (module, class, function and method docstrings with their
signatures) for the modelling API, the shortcuts, engines, plans, io and exceptions;
:func:`cookbook_passages` reads ``resources/corpus/*.md`` (error -> cause -> fix recipes written by
the project; each ``## <id> | <title>`` section is one passage with id ``cookbook:<id>``).
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import re
from pathlib import Path
from typing import Iterable, Literal

from pydantic import BaseModel, ConfigDict, Field

from tapas_mcp import _data

__all__ = ["Passage", "api_passages", "cookbook_passages", "corpus", "corpus_fingerprint", "up_version", "CORPUS_DIR", "API_MODULES"]

CORPUS_DIR = _data.resources("corpus")
MAX_TEXT = 2400

#: modules whose public classes and functions form the API corpus
API_MODULES = [
    "unified_planning.shortcuts",
    "unified_planning.model.problem",
    "unified_planning.model.abstract_problem",
    "unified_planning.model.action",
    "unified_planning.model.fluent",
    "unified_planning.model.object",
    "unified_planning.model.parameter",
    "unified_planning.model.variable",
    "unified_planning.model.types",
    "unified_planning.model.effect",
    "unified_planning.model.expression",
    "unified_planning.model.fnode",
    "unified_planning.model.timing",
    "unified_planning.model.metrics",
    "unified_planning.model.problem_kind",
    "unified_planning.model.mixins",
    "unified_planning.model.transition",
    "unified_planning.engines.results",
    "unified_planning.engines.factory",
    "unified_planning.engines.mixins",
    "unified_planning.plans.plan",
    "unified_planning.plans.sequential_plan",
    "unified_planning.io.pddl_writer",
    "unified_planning.io.pddl_reader",
    "unified_planning.exceptions",
    "unified_planning.environment",
]


class Passage(BaseModel):
    """One retrievable passage."""

    model_config = ConfigDict(extra="forbid")

    id: str = Field(description="stable id: 'cookbook:<id>' or 'api:<qualified name>'")
    title: str
    text: str
    source: Literal["cookbook", "api"]


def up_version() -> str:
    """The installed unified_planning version (the API corpus depends on it)."""
    import unified_planning  # lazy: UP (~1 s), only to read its version

    return str(getattr(unified_planning, "__version__", "unknown"))


# -- cookbook ------------------------------------------------------------------------------

_HEAD = re.compile(r"^## +([a-z0-9][a-z0-9_.-]*) *\| *(.+?) *$", re.M)


def cookbook_passages(directory: Path | None = None) -> list[Passage]:
    """Every ``## <id> | <title>`` section of ``resources/corpus/*.md`` as a passage."""
    out: list[Passage] = []
    seen: set[str] = set()
    for path in sorted((directory or CORPUS_DIR).glob("*.md")):
        text = path.read_text(encoding="utf-8")
        heads = list(_HEAD.finditer(text))
        for i, m in enumerate(heads):
            body = text[m.end() : heads[i + 1].start() if i + 1 < len(heads) else len(text)].strip()
            pid = f"cookbook:{m.group(1)}"
            if pid in seen:
                raise ValueError(f"duplicate cookbook id {pid} in {path.name}")
            seen.add(pid)
            out.append(Passage(id=pid, title=m.group(2), text=f"{m.group(2)}\n{body}", source="cookbook"))
    return out


# -- API introspection ---------------------------------------------------------------------


def _doc(obj: object) -> str:
    d = inspect.getdoc(obj) or ""
    d = re.sub(r"\n{3,}", "\n\n", d)
    return d.strip()


_FWD = re.compile(r"ForwardRef\('(?:[\w]+\.)*(\w+)'\)|'(?:up|unified_planning)\.(?:[\w]+\.)*(\w+)'")


def _sig(obj: object) -> str:
    try:
        text = str(inspect.signature(obj))
    except (TypeError, ValueError):
        return "(...)"
    return _FWD.sub(lambda m: m.group(1) or m.group(2), text)


def _public(name: str) -> bool:
    return not name.startswith("_") or name == "__init__"


def _is_up(obj: object) -> bool:
    mod = getattr(obj, "__module__", "") or ""
    return mod.startswith("unified_planning")


def _clip(text: str) -> str:
    return text if len(text) <= MAX_TEXT else text[: MAX_TEXT - 3] + "..."


def _class_passages(cls: type, seen: set[str]) -> Iterable[Passage]:
    qual = f"{cls.__module__}.{cls.__qualname__}"
    if qual in seen:
        return
    seen.add(qual)
    bases = ", ".join(b.__name__ for b in cls.__bases__ if b is not object)
    methods: list[tuple[str, object]] = []
    for name, member in inspect.getmembers(cls):
        if not _public(name) or name.startswith("__") and name != "__init__":
            continue
        fn = member.fget if isinstance(member, property) else member
        if not (inspect.isfunction(fn) or inspect.ismethod(fn)) or not _is_up(fn):
            continue
        methods.append((name, member))
    init_sig = _sig(cls.__init__) if "__init__" in cls.__dict__ else _sig(cls)
    names = ", ".join(n for n, _ in methods if n != "__init__")
    head = f"class {cls.__name__}({bases}) in {cls.__module__}\n{cls.__name__}{init_sig.replace('(self, ', '(').replace('(self)', '()')}"
    body = _doc(cls)
    yield Passage(
        id=f"api:{qual}",
        title=f"class {cls.__name__}",
        text=_clip(f"{head}\n{body}\nMembers: {names}"),
        source="api",
    )
    for name, member in methods:
        if name == "__init__":
            continue
        is_prop = isinstance(member, property)
        fn = member.fget if is_prop else member
        owner = getattr(fn, "__qualname__", name).rsplit(".", 1)[0]
        key = f"{getattr(fn, '__module__', '')}.{getattr(fn, '__qualname__', name)}"
        doc = _doc(member if not is_prop else fn)
        if not doc:
            continue
        if key in seen:  # a mixin method documented once, under the defining class ...
            continue
        seen.add(key)
        sig = "" if is_prop else _sig(fn).replace("(self, ", "(").replace("(self)", "()")
        kind = "property" if is_prop else "method"
        # ... but named after the public class it was found on (Problem.add_fluent, not FluentsSetMixin)
        yield Passage(
            id=f"api:{qual}.{name}",
            title=f"{cls.__name__}.{name}",
            text=_clip(f"{kind} {cls.__name__}.{name}{sig}  (defined in {owner})\n{doc}"),
            source="api",
        )


def api_passages(modules: list[str] | None = None) -> list[Passage]:
    """Passages for the public classes/functions of :data:`API_MODULES` in the installed UP."""
    out: list[Passage] = []
    seen: set[str] = set()
    # The public face first, so mixin methods are filed under the class users call them on.
    import unified_planning.model as upm  # lazy: UP (~1 s), when the corpus is built

    for cls_name in ("Problem", "InstantaneousAction", "DurativeAction", "Fluent", "Object", "Parameter", "Variable"):
        cls = getattr(upm, cls_name, None)
        if isinstance(cls, type):
            out.extend(_class_passages(cls, seen))
    for modname in modules or API_MODULES:
        try:
            mod = importlib.import_module(modname)
        except Exception:  # pragma: no cover - an optional UP module missing
            continue
        mdoc = _doc(mod)
        if mdoc and f"mod:{modname}" not in seen:
            seen.add(f"mod:{modname}")
            out.append(Passage(id=f"api:{modname}", title=f"module {modname}", text=_clip(f"module {modname}\n{mdoc}"), source="api"))
        for name, obj in sorted(vars(mod).items()):
            if name.startswith("_") or not _is_up(obj):
                continue
            if inspect.isclass(obj):
                out.extend(_class_passages(obj, seen))
            elif inspect.isfunction(obj):
                key = f"{obj.__module__}.{obj.__qualname__}"
                doc = _doc(obj)
                if key in seen or not doc:
                    continue
                seen.add(key)
                short = modname if modname == "unified_planning.shortcuts" else obj.__module__
                out.append(
                    Passage(
                        id=f"api:{short}.{name}",
                        title=f"{name}()",
                        text=_clip(f"function {name}{_sig(obj)} in {short}\n{doc}"),
                        source="api",
                    )
                )
    # ids must be unique (the same class can be re-exported under several modules)
    uniq: dict[str, Passage] = {}
    for p in out:
        uniq.setdefault(p.id, p)
    return list(uniq.values())


def corpus() -> list[Passage]:
    """The whole corpus: cookbook first, then the API passages."""
    return cookbook_passages() + api_passages()


def corpus_fingerprint(passages: list[Passage]) -> str:
    """A short hash of ids and texts (with the UP version): the index is rebuilt when it changes."""
    h = hashlib.sha256(up_version().encode())
    for p in passages:
        h.update(b"\0" + p.id.encode() + b"\0" + p.text.encode())
    return h.hexdigest()[:16]
