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
