"""One mapping library: a generated model's names and shapes matched to a reference's.

Used by the benchmark judge (``bench judge``, ``bench llmp``), the world Validator's goal check
and re-planning from observed facts. Names first, then structure, then steps or extension:

* :mod:`~tapas_mcp.planning.mapping.names`: actions, objects and types by name
  (:mod:`tapas_mcp.vocab` tokens and normalised spelling, stop words, plural ``s``);
* :mod:`~tapas_mcp.planning.mapping.facts`: a problem's facts read from PDDL with the planning
  layer's reader; what a ground truth offers (:func:`~tapas_mcp.planning.mapping.facts.ground_truth_info`);
* :mod:`~tapas_mcp.planning.mapping.objects`: unnamed objects assigned by structure (the facts);
* :mod:`~tapas_mcp.planning.mapping.plans`: :func:`~tapas_mcp.planning.mapping.plans.map_plan`, the
  schema-level renaming of a plan into ground-truth names;
* :mod:`~tapas_mcp.planning.mapping.steps`: step correspondence for actions of another shape
  (:func:`~tapas_mcp.planning.mapping.steps.correspond`);
* :mod:`~tapas_mcp.planning.mapping.predicates`: a model predicate mapped onto a world's
  vocabulary by spelling, name tokens and argument kinds, or by extension;
* :mod:`~tapas_mcp.planning.mapping.info`: the data models (facts, ground truth, mappings).

Import the module you need (this package imports none of them: ``predicates`` reads the worlds'
tables, ``steps`` the PDDL parser, and a caller should pay only for what it uses).
"""
