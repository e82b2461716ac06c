# dexforge parameters: one section per stage. The top level is the `default` profile (small:
# the whole graph runs in minutes on 2 cores; `dvc repro` runs it). `profiles.full` states the
# paper-scale settings (`python -m pipeline.stage NAME --profile full`).
# Every key is documented by `python -m pipeline.stage NAME --describe`.

decompose:
  source: procedural          # procedural catalog in assets/objects/ | ycb
  ycb_root: ""                # e.g. /data/ycb (<id>_<name>/google_16k/textured.obj)
  objects: []                 # empty = every object of the source
  decimate_faces: 2000
  threshold: 0.05
  max_convex_hull: 24
  preprocess_resolution: 50
  seed: 0

profiles:
  full:
    decompose:
      source: ycb
      ycb_root: ../ycb          # the 88-object YCB download (see README)
      decimate_faces: 4000
      threshold: 0.04
