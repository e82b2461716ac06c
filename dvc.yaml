# dexforge stage graph. `dvc repro` runs the default profile of params.yaml.
# Every stage writes data/<stage>/shard-*/ with a manifest; `persist` keeps finished shards so a
# rerun resumes (the stage itself skips shards whose manifest verifies).
# tests/test_dvc_yaml.py checks every entry against the stage registry and the code: deps are
# the import closure (+ assets read, data/<input>), params the sections of the params hash (the
# stage's own and every upstream one), outs data/<stage> and metrics/<stage>.json.
stages:
  decompose:
    cmd: python -m pipeline.stage decompose --strict
    deps:
      - pipeline
      - stages/decompose
      - assets/objects
      # When decompose.source is ycb, add the YCB root here so DVC tracks its content:
      # - /path/to/ycb
    params:
      - decompose
    outs:
      - data/decompose:
          persist: true
    metrics:
      - metrics/decompose.json:
          cache: false
  contacts:
    cmd: python -m pipeline.stage contacts --strict
    deps:
      - pipeline
      - stages/contacts
      - stages/decompose
      - stages/ik
      - stages/sim
      - assets/hands
      - data/decompose
    params:
      - contacts
      - decompose
    outs:
      - data/contacts:
          persist: true
    metrics:
      - metrics/contacts.json:
          cache: false
  synthesize:
    # all synthesize.num_shards shards in one run: the items of each shard spread over every
    # core, and the workers (their imports, compiled scenes) live across the shards
    cmd: python -m pipeline.stage synthesize --strict
    deps:
      - pipeline
      - stages/synthesize
      - stages/contacts
      - stages/decompose
      - stages/datasets
      - stages/relocation
      - stages/sim
      - stages/ik
      - assets/hands
      - data/decompose
      - data/contacts
    params:
      - synthesize
      - decompose
      - contacts
    outs:
      - data/synthesize:
          persist: true
    metrics:
      - metrics/synthesize.json:
          cache: false
  held_states:
    cmd: python -m pipeline.stage held_states --strict
    deps:
      - pipeline
      - stages/held_states
      - stages/held
      - stages/sim
      - stages/contacts
      - stages/decompose
      - stages/ik
      - assets/hands
      - data/decompose
      - data/contacts
    params:
      - held_states
      - decompose
      - contacts
    outs:
      - data/held_states:
          persist: true
    metrics:
      - metrics/held_states.json:
          cache: false
  release:
    # both held-state libraries are deps (the graph is static); release.held_source picks the
    # one the trials start from (a run loads only that one)
    cmd: python -m pipeline.stage release --strict
    deps:
      - pipeline
      - stages/release
      - stages/held_policy
      - stages/held_states
      - stages/held
      - stages/contacts
      - stages/decompose
      - stages/sim
      - assets/hands
      - data/decompose
      - data/contacts
      - data/held_states
      - data/held_policy
      - assets/mask_choices
    params:
      - release
      - decompose
      - contacts
      - held_states
      - primitives
      - held_policy
    outs:
      - data/release:
          persist: true
    metrics:
      - metrics/release.json:
          cache: false
  train:
    # one shard per model (tafonet, tafonet_no_cross, tafonet_no_shear, dexmove, contact), the
    # shards side by side on every core, longest first (each model single-threaded, so every
    # model is bit-identical to a one-worker run)
    cmd: python -m pipeline.stage train --strict
    deps:
      - pipeline
      - stages/train
      - stages/synthesize
      - stages/contacts
      - stages/decompose
      - stages/policies
      - stages/relocation
      - stages/sim
      - stages/ik
      - stages/datasets
      - assets/hands
      - data/decompose
      - data/contacts
      - data/synthesize
    params:
      - train
      - decompose
      - contacts
      - synthesize
    outs:
      - data/train:
          persist: true
    metrics:
      - metrics/train.json:
          cache: false
  evaluate:
    cmd: python -m pipeline.stage evaluate --strict
    deps:
      - pipeline
      - stages/evaluate
      - stages/relocation
      - stages/train
      - stages/synthesize
      - stages/contacts
      - stages/decompose
      - stages/ik
      - stages/datasets
      - stages/sim
      - stages/policies
      - assets/hands
      - data/decompose
      - data/contacts
      - data/synthesize
      - data/train
    params:
      - evaluate
      - decompose
      - contacts
      - synthesize
      - train
    outs:
      - data/evaluate:
          persist: true
    metrics:
      - metrics/evaluate.json:
          cache: false
  primitives:
    # one shard per skill (primitives.skills), side by side on every core; each skill's
    # policy trains single-threaded, so it is bit-identical to a one-worker run
    cmd: python -m pipeline.stage primitives --strict
    deps:
      - pipeline
      - stages/primitives
      - stages/held_states
      - stages/held
      - stages/decompose
      - stages/contacts
      - stages/datasets
      - stages/policies
      - stages/sim
      - assets/hands
      - assets/fixtures
      - data/decompose
      - data/contacts
      - data/held_states
    params:
      - primitives
      - decompose
      - contacts
      - held_states
    outs:
      - data/primitives:
          persist: true
    metrics:
      - metrics/primitives.json:
          cache: false
  held_policy:
    # held states from rollouts of the frozen Task-A policies (the held_states layout); release
    # starts from them with release.held_source: policy
    cmd: python -m pipeline.stage held_policy --strict
    deps:
      - pipeline
      - stages/held_policy
      - stages/primitives
      - stages/held_states
      - stages/held
      - stages/decompose
      - stages/contacts
      - stages/policies
      - stages/sim
      - assets/hands
      - data/decompose
      - data/contacts
      - data/held_states
      - data/primitives
    params:
      - held_policy
      - decompose
      - contacts
      - held_states
      - primitives
    outs:
      - data/held_policy:
          persist: true
    metrics:
      - metrics/held_policy.json:
          cache: false
  stabilize:
    # DexCompose's Task-A stabilizers (rsl-rl PPO): 4, one per shard, side by side on every
    # core; each single-threaded, so every stabilizer is bit-identical to a one-worker run
    cmd: python -m pipeline.stage stabilize --strict
    deps:
      - pipeline
      - stages/stabilize
      - stages/compose
      - stages/held_policy
      - stages/release
      - stages/primitives
      - stages/held_states
      - stages/held
      - stages/decompose
      - stages/contacts
      - stages/policies
      - stages/sim
      - assets/hands
      - data/decompose
      - data/contacts
      - data/held_states
      - data/held_policy
      - data/release
    params:
      - stabilize
      - decompose
      - contacts
      - held_states
      - primitives
      - held_policy
      - release
    outs:
      - data/stabilize:
          persist: true
    metrics:
      - metrics/stabilize.json:
          cache: false
  compose:
    # DexCompose's Task-B residuals (each with its Task A's trained stabilizer alongside) and
    # FullRes. residuals (rsl-rl PPO): 16 + 16, one per shard, side by side on every core; each
    # single-threaded, so every residual is bit-identical to a one-worker run
    cmd: python -m pipeline.stage compose --strict
    deps:
      - pipeline
      - stages/compose
      - stages/stabilize
      - stages/held_policy
      - stages/release
      - stages/primitives
      - stages/held_states
      - stages/held
      - stages/decompose
      - stages/contacts
      - stages/policies
      - stages/sim
      - assets/hands
      - data/decompose
      - data/contacts
      - data/held_states
      - data/held_policy
      - data/release
      - data/primitives
      - data/stabilize
    params:
      - compose
      - decompose
      - contacts
      - held_states
      - primitives
      - held_policy
      - release
      - stabilize
    outs:
      - data/compose:
          persist: true
    metrics:
      - metrics/compose.json:
          cache: false
  composite:
    # DexCompose's composite evaluation: every row (Frozen ... -Trans.) in one harness, the
    # Task-A phase of a rollout run once and restored for every (pair, row); the items (chunks
    # of one Task A's rollouts) side by side on every core; gathered/ holds the tables
    cmd: python -m pipeline.stage composite --strict
    deps:
      - pipeline
      - stages/composite
      - stages/compose
      - stages/stabilize
      - stages/release
      - stages/primitives
      - stages/held_policy
      - stages/held_states
      - stages/held
      - stages/decompose
      - stages/contacts
      - stages/policies
      - stages/sim
      - assets/hands
      - data/decompose
      - data/contacts
      - data/held_states
      - data/held_policy
      - data/primitives
      - data/release
      - data/stabilize
      - data/compose
      - assets/mask_choices
    params:
      - composite
      - decompose
      - contacts
      - held_states
      - primitives
      - held_policy
      - release
      - stabilize
      - compose
    outs:
      - data/composite:
          persist: true
    metrics:
      - metrics/composite.json:
          cache: false
plots:
  - data/train/shard-00000/plots/tafonet_loss.csv:
      x: step
      y: loss
  - data/train/shard-00003/plots/dexmove_loss.csv:
      x: step
      y: loss
  - data/train/shard-00004/plots/contact_loss.csv:
      x: step
      y: loss
  - data/evaluate/shard-00000/plots/success.csv:
      x: cell
      y: success_rate
      template: bar_horizontal
  - data/evaluate/shard-00000/plots/tactile_noise.csv:
      x: sigma
      y: closed_loop
  - data/compose/shard-00000/residuals/stabilizer__GraspBall/curves.csv:
      x: env_steps
      y: mean_return
  - data/compose/shard-00004/residuals/task_b__GraspBall__OpenDoor/curves.csv:
      x: env_steps
      y: mean_return
  - data/compose/shard-00020/residuals/fullres__GraspBall__OpenDoor/curves.csv:
      x: env_steps
      y: mean_return
  - data/composite/gathered/plots/success.csv:
      x: pair
      y: success_rate
      template: bar_horizontal
