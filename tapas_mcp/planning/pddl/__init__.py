"""The planning layer's PDDL text reader, usable on its own (no UP import).

* :mod:`tapas_mcp.planning.pddl.sexpr`: the one s-expression reader with its hygiene limits (size,
  NUL bytes, UTF-8, balance, depth), positions for error messages, and small helpers for atoms.
* :mod:`tapas_mcp.planning.pddl.decls`: the structure pass over a domain / problem tree (typed
  lists, sections, declarations), strict: a malformed declaration is a :class:`PDDLError`.
* :mod:`tapas_mcp.planning.pddl.normalize`: the rewrites UP 1.3 needs, one module per pass, each
  returning its edits and notes; :mod:`tapas_mcp.planning.pddl.names`: the map back to the user's names.
* :mod:`tapas_mcp.planning.pddl.explain`: UP's parser errors said in the user's terms.

:mod:`tapas_mcp.planning.pddl_io` (UP parsing and writing) is built on them, and so are the
plan-mapping library's fact reader and re-planning's model view.
"""
