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
      - stages/datasets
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
