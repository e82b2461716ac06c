"""The stabilize stage: DexCompose's Task-A residual stabilizers (PPO, one per Task-A skill),
trained before the compose stage's Task-B residuals, which run them alongside (the paper's
training order). Artifact: read through :mod:`stages.stabilize.reader`; the training code is
the compose stage's (:mod:`stages.compose.training`), its configuration
:class:`stages.compose.config.StabilizeConfig` (the residual vocabulary's), both through
:mod:`stages.compose.reader`."""
