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

contacts:
  hand: dexforge_right
  modes: [push, grasp]
  push_samples: 32            # per object
  grasp_samples: 32
  chunk_size: 64
  num_shards: 1
  seed: 0
  solver: batched
  table: {size: [0.8, 0.8], height: 0.4, friction: [0.8, 0.005, 0.0001]}   # friction A
  sim: {timestep: 0.002, cone: pyramidal}

synthesize:
  num_shards: 4
  seed: 0
  configs_per_object: 12      # 0 = every push configuration
  distance: 0.10              # [m] wrist travel (paper: 0.5)
  augment_sigmas: [0.0, 0.002]
  mcap_episodes: 1

held_states:
  grasp_source: ik_seed       # IK grasps with thumb opposition (contacts' grasps do not survive lifting yet)
  skills: [GraspBall, PickStick, PickCan, PourMug]
  max_attempts: 64
  chunk_size: 8
  seed: 0

release:
  skills: [GraspBall, PourMug]   # skills whose held-state library is non-empty
  task_b: [OpenDoor, PushButton, OpenMicrowave, TurnOnSwitch]
  trials_per_mask: 4
  chunk_size: 32
  selector: {kind: heuristic, min_released: 2}
  seed: 0

profiles:
  full:
    decompose:
      source: ycb
      ycb_root: ../ycb          # the 88-object YCB download (see README)
      decimate_faces: 4000
      threshold: 0.04
    contacts:
      push_samples: 14000       # 88 objects x 28k samples -> ~412k accepted at ~17 % acceptance
      grasp_samples: 14000
      num_shards: 64
    synthesize:
      num_shards: 1000
      configs_per_object: 0
      distance: 0.5
      augment_sigmas: [0.0, 0.001, 0.002, 0.003, 0.004]   # 412k configs x 5 -> ~2M trajectories
    held_states: {max_attempts: 5120, chunk_size: 64}   # ~4096 states per skill at 80-92 % success
    release: {trials_per_mask: 64, chunk_size: 256}
