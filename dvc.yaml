# dexforge stage graph. `dvc repro` runs the default profile of params.yaml.
# Every stage writes data/<stage>/shard-*/ with a manifest; `persist` keeps finished shards so a
# rerun resumes (the stage itself skips shards whose manifest verifies).
stages:
  decompose:
    cmd: python -m pipeline.stage decompose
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
    cmd: python -m pipeline.stage contacts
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
    outs:
      - data/contacts:
          persist: true
    metrics:
      - metrics/contacts.json:
          cache: false
  synthesize:
    matrix:
      shard: ["00000", "00001", "00002", "00003"]   # synthesize.num_shards shards
    cmd: python -m pipeline.stage synthesize --shard ${item.shard}
    deps:
      - pipeline
      - stages/synthesize
      - stages/contacts
      - stages/decompose
      - stages/datasets
      - stages/relocation
      - stages/sim
      - stages/ik
      - data/decompose
      - data/contacts
    params:
      - synthesize
    outs:
      - data/synthesize/shard-${item.shard}:
          persist: true
  synthesize_metrics:
    cmd: python -m pipeline.stage synthesize --gather
    deps:
      - data/synthesize/shard-00000
      - data/synthesize/shard-00001
      - data/synthesize/shard-00002
      - data/synthesize/shard-00003
    metrics:
      - metrics/synthesize.json:
          cache: false
  held_states:
    cmd: python -m pipeline.stage held_states
    deps:
      - pipeline
      - stages/held_states
      - stages/sim
      - stages/contacts
      - stages/decompose
      - stages/ik
      - assets/hands
      - data/decompose
      - data/contacts
    params:
      - held_states
      - contacts
    outs:
      - data/held_states:
          persist: true
    metrics:
      - metrics/held_states.json:
          cache: false
  release:
    cmd: python -m pipeline.stage release
    deps:
      - pipeline
      - stages/release
      - stages/held_states
      - stages/contacts
      - stages/decompose
      - stages/sim
      - data/decompose
      - data/contacts
      - data/held_states
    params:
      - release
      - held_states
      - contacts
    outs:
      - data/release:
          persist: true
    metrics:
      - metrics/release.json:
          cache: false
  train:
    matrix:
      shard: ["00000", "00001", "00002", "00003", "00004"]   # models: tafonet, tafonet_no_cross, tafonet_no_shear, dexmove, contact
    cmd: python -m pipeline.stage train --shard ${item.shard}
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
      - data/decompose
      - data/contacts
      - data/synthesize
    params:
      - train
    outs:
      - data/train/shard-${item.shard}:
          persist: true
  train_metrics:
    cmd: python -m pipeline.stage train --gather
    deps:
      - data/train/shard-00000
      - data/train/shard-00001
      - data/train/shard-00002
      - data/train/shard-00003
      - data/train/shard-00004
    metrics:
      - metrics/train.json:
          cache: false
  evaluate:
    cmd: python -m pipeline.stage evaluate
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
      - data/decompose
      - data/contacts
      - data/synthesize
      - data/train
    params:
      - evaluate
      - train
      - synthesize
    outs:
      - data/evaluate:
          persist: true
    metrics:
      - metrics/evaluate.json:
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
