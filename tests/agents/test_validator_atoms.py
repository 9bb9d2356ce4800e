"""The validator reads goal atoms with the one PDDL reader (planning.pddl.sexpr.read_atom, issue 23): the
same (predicate, arguments) as the regular expression it replaced, spelled as written."""

from __future__ import annotations

import re

import pytest

from tapas_mcp.planning.pddl.sexpr import read_atom

_OLD_ATOM = re.compile(r"^\(\s*([^\s()]+)((?:\s+[^\s()]+)*)\s*\)$")  # the reader before issue 23 (the oracle)


def _old(atom: str):
    m = _OLD_ATOM.match(atom.strip())
    return None if not m else (m.group(1), m.group(2).split())


@pytest.mark.parametrize("atom", [
    "(on a b)", "( on  a   b )", "(onTable A)", "  (is-open fridge)\n", "(handempty)", "(at robot1 tile_1-1)",
    "(on\ta\n b)", "(= x 1)", "(not (on a b))", "(and (on a b) (on b c))", "(on a b) (on b c)", "on a b", "()",
    "(on a b", "on a b)", "", "   ", "((on a b))", "(on (a) b)",
])
def test_atoms_read_as_before(atom):
    assert read_atom(atom) == _old(atom)


def test_the_validator_grounds_a_camel_case_atom_through_the_reader():
    from tapas_mcp.agents.validator import WorldView, ground_atom  # WorldView as the validator imports it

    view = WorldView(world="tabletop", skills=[], kinds={"a": "block", "b": "block", "table": "table"})
    assert ground_atom("(onTable a)", view, set())[0] == "(on-table a)"
    assert ground_atom("(not (onTable a))", view, set()) == (None, "not a plain atom")
