"""The one s-expression reader for PDDL text, with its hygiene limits.

:func:`clean_text` checks raw text before anything parses it: size cap, no NUL bytes, strict UTF-8
(a BOM is stripped), line ends and tabs normalised. :func:`read_forms` builds the tree: ``;``
comments are skipped, atoms are lower-cased (PDDL is case-insensitive), parentheses must balance
and nest at most ``max_depth`` levels (UP's recursive grammar would hit ``RecursionError`` long
before a hostile file ends). Every failure is a :class:`tapas_mcp.errors.PDDLError` with the line
and column. :func:`read_define` is the file-level entry (exactly one ``(define ...)``);
:func:`read_sexprs` reads a text in one call (e.g. one atom ``(on a b)``).

Nodes keep their offsets in the source (:class:`Atom`, :class:`SList`), so a rewrite can edit the
text in place and messages can point at the user's lines.
"""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass
from typing import Any, Union

from tapas_mcp.errors import PDDLError

__all__ = ["DEFAULT_MAX_BYTES", "MAX_DEPTH", "NUMBER_RE", "Atom", "Node", "SList", "Source", "clean_text",
           "flat_atom", "read_atom", "read_define", "read_forms", "read_sexprs", "render"]

MAX_DEPTH = 40
DEFAULT_MAX_BYTES = 2_000_000
NUMBER_RE = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)$")
_TOKEN_RE = re.compile(r"\(|\)|;[^\n]*|[^\s();]+")


@dataclass
class Atom:
    """A token (lower-cased) and its offsets in the source."""

    text: str
    start: int
    end: int


@dataclass
class SList:
    """A parenthesised list and its offsets (``end`` is just after its ``)``)."""

    items: list
    start: int
    end: int = -1

    def head(self) -> str | None:
        return self.items[0].text if self.items and isinstance(self.items[0], Atom) else None


Node = Union[Atom, SList]


class Source:
    """Text of one PDDL file or fragment (``label``: 'domain', 'problem', 'atom' ...) with position helpers."""

    def __init__(self, text: str, label: str):
        self.text = text
        self.label = label
        self._starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def pos(self, offset: int) -> tuple[int, int]:
        i = bisect.bisect_right(self._starts, offset) - 1
        return i + 1, offset - self._starts[i] + 1

    def err(self, msg: str, offset: int | None = None, hint: str | None = None) -> PDDLError:
        details: dict[str, Any] = {"file": self.label}
        where = ""
        if offset is not None:
            line, col = self.pos(offset)
            details.update(line=line, col=col)
            where = f" (line {line}, col {col})"
        return PDDLError(f"{self.label} PDDL{where}: {msg}", hint=hint, details=details)

    def snippet(self, node: Node) -> str:
        """The node's text with its whitespace collapsed (comments inside are kept)."""
        return " ".join(self.text[node.start:node.end].split())


def clean_text(raw: str | bytes, label: str, max_bytes: int) -> str:
    """Size cap, NUL bytes, strict UTF-8 with BOM stripping; returns the text."""
    if isinstance(raw, (bytes, bytearray)):
        data = bytes(raw)
        if len(data) > max_bytes:
            raise PDDLError(f"{label} PDDL is {len(data)} bytes, more than the limit of {max_bytes}",
                            hint="send a smaller file", details={"file": label})
        if b"\x00" in data:
            off = data.index(b"\x00")
            raise PDDLError(f"{label} PDDL contains a NUL byte at byte offset {off}",
                            hint="PDDL is plain text; remove binary data", details={"file": label})
        if data.startswith(b"\xef\xbb\xbf"):
            data = data[3:]
        try:
            text = data.decode("utf-8", errors="strict")
        except UnicodeDecodeError as exc:
            before = data[: exc.start]
            line = before.count(b"\n") + 1
            raise PDDLError(f"{label} PDDL is not valid UTF-8 (line {line}, byte offset {exc.start}: {exc.reason})",
                            hint="send the text UTF-8 encoded", details={"file": label, "line": line}) from None
    elif isinstance(raw, str):
        text = raw
        if "\x00" in text:
            src = Source(text, label)
            raise src.err("contains a NUL character", text.index("\x00"), hint="PDDL is plain text; remove binary data")
        try:
            size = len(text.encode("utf-8"))
        except UnicodeEncodeError:
            raise PDDLError(f"{label} PDDL contains unencodable characters (lone surrogates)",
                            details={"file": label}) from None
        if size > max_bytes:
            raise PDDLError(f"{label} PDDL is {size} bytes, more than the limit of {max_bytes}",
                            hint="send a smaller file", details={"file": label})
        if text.startswith("\ufeff"):
            text = text[1:]
    else:
        raise PDDLError(f"{label} PDDL must be text, not {type(raw).__name__}", details={"file": label})
    if not text.strip():
        raise PDDLError(f"{label} PDDL is empty", hint="send a (define ...) form", details={"file": label})
    return text.replace("\r\n", "\n").replace("\r", "\n").replace("\t", " ")



def read_forms(src: Source, *, max_depth: int = MAX_DEPTH, outside: str = "(define ...)") -> list[SList]:
    """The top-level lists of ``src`` (atoms lower-cased, comments skipped); hygiene errors:
    nesting deeper than ``max_depth``, unbalanced parentheses, text outside of a list (``outside``
    names what was expected, for the message)."""
    text = src.text
    stack: list[SList] = []
    top: list[SList] = []
    for m in _TOKEN_RE.finditer(text):
        tok = m.group()
        if tok[0] == ";":
            continue
        if tok == "(":
            if len(stack) >= max_depth:
                raise src.err(f"parentheses nested more than {max_depth} levels deep", m.start(),
                              hint="flatten the formula (e.g. one (and ...) with many conjuncts)")
            node = SList([], m.start())
            (stack[-1].items if stack else top).append(node)
            stack.append(node)
        elif tok == ")":
            if not stack:
                raise src.err("unbalanced parentheses: this ')' closes nothing", m.start(),
                              hint="remove the extra ')' or add the missing '('")
            stack.pop().end = m.end()
        else:
            if not stack:
                raise src.err(f"unexpected text {tok[:40]!r} outside of {outside}", m.start())
            stack[-1].items.append(Atom(tok.lower(), m.start(), m.end()))
    if stack:
        opened = stack[-1]
        what = " ".join(a.text for a in opened.items[:2] if isinstance(a, Atom))
        raise src.err(f"unbalanced parentheses: the '(' of '({what} ...' is never closed "
                      f"({len(stack)} missing ')' at the end; the text may be truncated)", opened.start,
                      hint="add the missing ')' (or send the complete file)")
    return top


def read_define(src: Source) -> SList:
    """The single top-level ``(define ...)`` of a domain or problem file (see :func:`read_forms`)."""
    top = read_forms(src)
    if not top:
        raise src.err("no (define ...) form found")
    if len(top) > 1:
        raise src.err("more than one top-level form; a file holds exactly one (define ...)", top[1].start,
                      hint="send the domain and the problem as separate texts")
    root = top[0]
    if root.head() != "define":
        raise src.err("the file must start with (define ...)", root.start)
    return root


def read_sexprs(text: str | bytes, *, label: str = "pddl", max_bytes: int = DEFAULT_MAX_BYTES,
                max_depth: int = MAX_DEPTH, outside: str = "(...)") -> tuple[Source, list[SList]]:
    """:func:`clean_text` then :func:`read_forms`: the cleaned source and its top-level lists."""
    src = Source(clean_text(text, label, max_bytes), label)
    return src, read_forms(src, max_depth=max_depth, outside=outside)


def render(node: Node) -> str:
    """A node as compact text: ``(on a b)`` (single spaces, no comments)."""
    if isinstance(node, SList):
        return "(" + " ".join(render(x) for x in node.items) + ")"
    return node.text


def flat_atom(node: Any) -> tuple[str, list[str]] | None:
    """(head, args) of a flat list of atoms such as ``(on a b)``, else None."""
    if not isinstance(node, SList) or not node.items or not all(isinstance(x, Atom) for x in node.items):
        return None
    return node.items[0].text, [x.text for x in node.items[1:]]


def read_atom(text: str) -> tuple[str, list[str]] | None:
    """(head, args) of a text that is exactly one flat atom, spelled as written (case kept: ``(onTable
    A)`` -> ``('onTable', ['A'])``); None when it is anything else (nested, several forms, text outside
    the parentheses, unbalanced, empty)."""
    try:
        src, forms = read_sexprs(text, label="atom", max_depth=2)
    except PDDLError:
        return None
    if len(forms) != 1 or flat_atom(forms[0]) is None:
        return None
    written = [src.text[a.start:a.end] for a in forms[0].items]
    return written[0], written[1:]
