"""The composite stage (DexCompose): the 16-pair composite evaluation, every row in one harness.

Modules: ``config``, ``methods`` (the rows), ``items`` (work items, plan checks), ``seeds``
(evaluation seeds, disjointness), ``selection`` (mask selectors), ``reuse`` (the Task-A phase
run once, restored for every row), ``rollouts`` (one item's records), ``recording`` (MCAP with
ownership), ``report`` / ``preservation`` / ``outputs`` / ``table`` (the numbers and tables)
and ``stage`` (the registered stage).
"""

__all__: list[str] = []
