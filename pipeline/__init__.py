"""dexforge's pipeline framework: configuration, artifacts, executors, CLI and logging.

The framework knows nothing about robotics. Stages (in the ``stages`` package) register
themselves with :func:`pipeline.registry.register`; the CLI (``python -m pipeline.stage``)
only parses arguments, looks the stage up and hands it to :func:`pipeline.runner.run_stage`.
"""

__version__ = "0.1.0"
