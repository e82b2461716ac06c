"""DexCompose's composition (issue 28): the composite environment, masked action synthesis,
the runtime composition of two frozen skills, and the compose stage's residual PPO policies.

The composite evaluation stage is :mod:`stages.composite`; it reads this stage's artifact only
through :mod:`stages.compose.reader`.
"""
