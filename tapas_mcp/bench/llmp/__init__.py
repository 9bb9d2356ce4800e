"""``tapas-mcp bench llmp`` (:mod:`.cli`): the paper's protocol (its Table I) on the LLM+P domains, or on any
folder of domains in the LLM+P layout (:class:`.dataset.Dataset`; domain names are the folder names).

Modules: :mod:`.dataset` (the data folder), :mod:`.script` (scripted replies for smoke runs),
:mod:`.user` (the simulated user), :mod:`.records` (what a record holds), :mod:`.runner` (the two
stages), :mod:`.judging` (the judge's fields, ``--rejudge``), :mod:`.cli` (the command line).

Stage 1 (per configuration, domain, repetition): the Domain Generator writes the domain from
``domain.nl`` (critic loop as in the product). Downstream feedback is allowed: unless
``--probe none``, the Initial State and Goal Generators then formulate the domain's *in-context
example* problem (``p_example.nl``, not one of the test problems) and may ask the Domain
Generator for changes (``missing_or_incorrect_fluent``, ``action_modification``); the domain
version after that is the stage-1 domain.

Stage 2 (per configuration, domain, problem, repetition): a fresh workspace gets the stage-1
domain (or, with ``--gt-domain``, the ground-truth domain written as UP code), the agents
formulate the initial state (from the whole ``pNN.nl``) and the goal (from its "Your goal is ..."
part); when they ask the user, the simulated user (:class:`.user.BenchUser`, ``--user``) answers and the
stage resumes. The model is solved (``ops.planning_ops.solve``) and, as in ``plan_task``, the
plan-intent check runs (``ops.llm.check_plan_intent``: a violated requirement of the text goes
back to the Goal Generator and the task is solved again; off with ``TAPAS_AGENT_INTENT_CHECK=0``;
a revision's questions are answered by the simulated user too). The plan after the check (the
revised one when revised) is judged (:mod:`tapas_mcp.bench.judge`): renamed into the ground-truth
vocabulary (:mod:`tapas_mcp.planning.mapping`: by name, else by the generated problem's facts) or,
when its actions have another shape, matched step by step (:mod:`tapas_mcp.planning.mapping.steps`), and
validated against the ground-truth domain and problem (tyreworld: against
``domain_validation.pddl``, as LLM+P gave VAL, and, recorded beside it, against the stricter
``domain.pddl``). Success = a valid plan there. ``--rejudge --out DIR`` judges the records of an
earlier run again (no LLM call) and rewrites the report.

Each problem record also carries ``assumptions`` (every generation's), ``memories`` (applied and
declined, with the reason), ``intent_check`` (verdict, rounds, revisions, violated requirements,
note; ``not_run`` with the reason when it did not run), ``llm_by_agent``, ``intent_check_cost``
(the LLM calls and tokens of the check's own calls: the checker and the goal revisions it caused)
and ``without_check`` (the record's calls and tokens minus that cost).

Every record is a JSON file under ``--out/records/<config>/<domain>/`` written atomically when it
is complete, so an interrupted run (Ctrl-C) resumes where it stopped; at the end the report
(:mod:`tapas_mcp.bench.report`) is written: ``table.md``, ``records.json``, ``chart.png``.

Data anomalies are computed, not listed (:meth:`.dataset.Dataset.duplicate_of`,
:meth:`.dataset.Dataset.goal_holds_initially`): duplicated problems (storage p12 = p01, tyreworld p09 = p02
in our copy) are run and counted (the paper counts 20) but flagged ``duplicate_of``; problems whose
goal holds initially (blocksworld p01, grippers p01/p20) have the empty plan as a valid plan.
"""
