"""The evaluate stage (see :mod:`stages.evaluate.stage`); harness, methods and report modules."""
