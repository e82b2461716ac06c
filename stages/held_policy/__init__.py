"""The held_policy stage: held states from rollouts of the frozen Task-A base policies."""
