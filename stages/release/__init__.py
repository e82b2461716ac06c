"""The release stage (DexCompose): finger-mask release tests and mask selection per task pair.

Modules: ``config``, ``masks`` (the 32 finger masks, expansion to action masks), ``trials``
(one release trial, per-mask statistics), ``sweep`` (the end-of-trial free-range sweep),
``selectors`` (heuristic, task_aware, external) and
``stage`` (the registered stage).
"""

__all__: list[str] = []
