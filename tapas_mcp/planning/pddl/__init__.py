"""The planning layer's PDDL text reader, usable on its own (no UP import).

* :mod:`tapas_mcp.planning.pddl.sexpr`: the one s-expression reader with its hygiene limits (size,
  NUL bytes, UTF-8, balance, depth), positions for error messages, and small helpers for atoms.
* :mod:`tapas_mcp.planning.pddl.decls`: the structure pass over a domain / problem tree (typed
  lists, sections, declarations), strict: a malformed declaration is a :class:`PDDLError`.

:mod:`tapas_mcp.planning.pddl_io` (normalisation, UP parsing) is built on them, and so are the
plan-mapping library's fact reader and re-planning's model view.
"""
