# dexforge parameters: one section per stage. The top level is the `default` profile (small:
# the whole graph runs in minutes on 2 cores; `dvc repro` runs it). `profiles.study` is the scale
# of the seed studies in docs/experiments.md (hours on 2 cores); `profiles.full` states
# the paper-scale settings (`python -m pipeline.stage NAME --profile full`). Projected CPU-hours
# of each: README "Profile cost" (`python -m benchmarks.profile_cost`).
# Every key is documented by `python -m pipeline.stage NAME --describe`; the stage config classes'
# defaults are this default profile (tests/test_params_defaults.py), so a key left out here takes
# the same value. The measurements behind the chosen values: docs/experiments.md.

decompose:
  source: procedural          # procedural catalog in assets/objects/ | ycb
  ycb_root: ""                # e.g. /data/ycb (<id>_<name>/google_16k/textured.obj)
  objects: []                 # empty = every object of the source
  scales: [1.25]              # size augmentation: every training object also at 1.25x (<id>_x125, same density); held-out objects get no copy
  split:                      # the one object split (docs/experiments.md), read by train and evaluate; every other object trains
    validation: [bowl]        # tuning: evaluate.split validation
    test: [brick, mouse, book_hardcover, keyboard, can_large, can_small]   # the paper's six categories; evaluated once per change
  decimate_faces: 2000
  threshold: 0.05
  max_convex_hull: 24         # hulls of the fixed pipeline, kept where their collision surface is within the fidelity bound
  hull_cap: 64                # adaptive budget: most hulls where the surface needs more (cavities, thin walls; props.json "fidelity")
  fidelity_p95: 2.0           # [mm] bound on the collision surface's distance to the scan, each way: p95
  fidelity_max: 6.0           # [mm] and largest
  preprocess_resolution: 50
  seed: 0

contacts:
  hand: dexforge_right
  modes: [push, grasp]        # + hold for held_states' grasp_source contacts (off: nothing else reads hold rows)
  push_samples: 32            # per object
  grasp_samples: 32
  hold_samples: 16            # with mode hold: DexCompose's retention grasps (held_states with grasp_source contacts reads max_attempts of them)
  chunk_size: 256
  num_shards: 1
  seed: 0
  solver: batched
  table: {size: [0.8, 0.8], height: 0.4, friction: [0.8, 0.005, 0.0001]}   # friction A
  sim: {timestep: 0.002, cone: pyramidal}

synthesize:
  num_shards: 4
  seed: 0
  configs_per_object: 0       # 0 = every push configuration
  distance: 0.09              # [m] wrist travel (paper: 0.5); covers evaluate.goal_distance
  yaw_range: 90.0             # [deg] wrist yaw over a push, drawn per attempt (covers evaluate.yaw_bins)
  attempts: 32                # push directions tried per configuration
  pushes_per_config: 8        # accepted pushes kept per configuration
  augment_sigmas: [0.0, 0.002]
  mcap_episodes: 1

held_states:
  grasp_source: ik_seed       # where each attempt's grasp comes from: ik_seed | contacts (the contacts stage's rows)
  contacts_mode: hold         # with grasp_source contacts: the hold rows (DexCompose's retention grasps)
  seed_skills: [PickStick]    # with grasp_source contacts: IK seed grasps for these skills
  skills: [GraspBall, PickStick, PickCan, PourMug]
  max_attempts: 64
  chunk_size: 8
  mcap_samples: 1             # disturbance tests per shard also written as MCAP
  seed: 0

release:
  skills: [GraspBall, PickStick, PickCan, PourMug]
  held_source: policy         # the held states the trials start from: policy (held_policy: the frozen Task-A policies' end states) | ik (held_states)
                              # policy stores 113/128 attempts (88 %) on this profile, the IK seeds 212/256 (83 %); per skill PickStick is lower (17/32 vs 56/64)
  task_b: [OpenDoor, PushButton, OpenMicrowave, TurnOnSwitch]
  trials_per_mask: 4
  chunk_size: 32
  trial: {clean_force: 0.2, clean_displacement: 0.01, clean_window: 0.25}
  # the seed's AgentSelect: an LLM's answers to the release prompts (assets/mask_choices/README.md);
  # heuristic (the seed's baseline) and task_aware are compared in composite.selectors
  selector: {kind: external, choices_file: assets/mask_choices/llm.json, min_released: 2}
  mcap_samples: 1
  seed: 0

train:
  num_shards: 5               # = len(models): shard k trains models[k] (one DVC sub-stage each)
  seed: 0
  models: [tafonet, tafonet_no_cross, tafonet_no_shear, dexmove, contact]   # study/full add dexmove_no_force, dexmove_no_tactile (~150 CPU-s each)
  history: 4
  future: 4
  threads: 1
  checkpoint_every: 100
  log_every: 10
  tafonet: {d_model: 32, n_heads: 2, spatial_dim: 16, spatial_heads: 2, spatial_layers: 1, fusion_layers: 1, steps: 600, batch_size: 32, lr: 0.001, demos: true}   # demos: also DexMove's scripted demonstrations (the pinch forces it must forecast)
  dexmove: {d_model: 64, n_heads: 4, encoder_layers: 2, decoder_layers: 2, sampler_steps: 8, rotations: 1, object_frame: true, demos_per_object: 128, demo_grasps: best, demo_fitted_every: 2, opening_weight: 4, dagger_per_object: 0, history_noise: 0.01, steps: 4000, batch_size: 64, lr: 0.001}   # object frame: turn-invariant (rotations 1); demos: scripted closed-loop relocations of the training objects; opening_weight: their closure windows count 4x (docs/experiments.md)
  contact: {n_points: 128, point_width: 64, d_model: 64, n_blocks: 2, sampler_steps: 10, steps: 4000, batch_size: 64, lr: 0.001, rotations: 8, expert_placements: 8, expert_grasps: best, anchor: top, frame: goal, cloud: hull, score_weight: 0.0}   # expert placements: the scripted expert's pinches (its own choice of grasp config, as DexMove's demos start from) replace the pushes of objects that have one; anchor top: wrist relative to the cloud's top; frame goal: cloud, goal and hand turned so the goal points along +x; cloud hull: the hull vertices (observed: a fresh noisy cloud per sample); score_weight 0: no learned placement score

evaluate:
  num_shards: 1
  seed: 0
  split: validation           # decompose.split part evaluated: validation (tuning) | test (once per change)
  # closed_loop: the paper's learned chain only (one contact-policy sample from a noisy observed
  # cloud, TaFo-Net, DexMove-Policy); closed_loop+refine: the disclosed privileged variant
  # (stages/evaluate/methods.py). study/full add no_desired_force, no_tactile (their models).
  methods: [closed_loop, closed_loop+refine, open_loop, wrist_only, no_cross_finger, no_shear, heuristic_force, oracle_placement, scripted]
  cloud_noise: 0.002          # [m] Gaussian noise of the observed cloud (sampled on the visual mesh)
  contact_samples: 1          # learned placement: 1 sample as drawn (>1: the best by the contact policy's learned score; needs train.contact.score_weight > 0)
  episodes_per_cell: 6        # rollouts per (yaw bin, friction) cell and method (36 per method; the time budget); the study profile runs 72
  yaw_bins: [0, 30, 60, 90]   # initial yaw error bins [deg]
  distance_bins: [0.0, 0.15, 0.30, 0.45]   # goal distance bins [m] (the paper's); goals drawn where they overlap goal_distance
  friction_unseen: 0.4        # friction B (A is the contacts/synthesize table friction)
  goal_distance: [0.05, 0.09] # the default keeps the short goals (the models are trained on 9 cm pushes); the study profile: the paper's 0-45 cm
  success_position: 0.02      # [m]
  success_yaw: 10.0           # [deg]
  max_time: 2.0               # [s] time limit at zero distance ...
  time_per_meter: 0.0         # [s/m] ... plus this per metre of goal distance (study: 3 s + 20 s/m = 12 s at 45 cm)
  replan_every: 2
  temperature: 0.0            # DexMove sampler noise scale (0: deterministic, mode-seeking)
  contact_candidates: 16      # closed_loop+refine: placements sampled; the best by a kinematic contact + push-direction check (learned methods: one sample)
  fit_pinch: true             # also refit each sample into a thumb-vs-fingers pinch of the surface (aimed along the goal)
  pinch_standoff: 0.003       # [m] the fitted pads' distance off the surface (the contacts stage's, which the demos start from)
  rim_clearance: 0.01         # [m] pinches with their pads this far below the object's top first
  close_frames: 4             # closed_loop+refine only: a scripted pinch closure first (fingers 0.25 rad past the placement, wrist held); the learned methods close by themselves
  penetration_step: 0.0       # [m] rank placements by penetration in steps of this size first (0: off)
  # the conditions (stages/evaluate/conditions.py), each on the grid's first tasks of every cell,
  # after the grid's rollouts; the default keeps them small for the time budget (36 rollouts)
  mass_scales: [1.0, 3.0]     # heavy variant: object mass and inertia x3, same geometry (1: the grid)
  heavy_methods: [closed_loop, no_shear, heuristic_force]
  heavy_episodes_per_cell: 1  # 6 heavy rollouts per method (study 12, full 30 per cell)
  tactile_noise: [0.0, 0.05, 0.1, 0.2]   # sigma in units of each reading's training std (0: the grid)
  noise_methods: [closed_loop]
  noise_episodes_per_cell: 1  # 6 rollouts per sigma (study 12, full 30 per cell)
primitives:
  skills: [GraspBall, PickStick, PickCan, PourMug, OpenDoor, PushButton, OpenMicrowave, TurnOnSwitch]
  num_shards: 8               # = len(skills): shard k builds skills[k]
  demos: 256                  # DART-noised expert demonstrations per skill (docs/experiments.md)
  eval_episodes: 32           # randomized episodes per skill, expert and frozen policy alike (the time budget; study: 256)
  mcap_samples: 1
  dart: {wrist_pos: 0.001, wrist_rot: 0.0075, joints: 0.0125, rho: 0.9}
  # a prediction every 2 steps, each step the mean of the overlapping chunks (docs/experiments.md)
  policy: {history: 2, horizon: 8, execute: 2, ensemble: true, ensemble_decay: 0.0, width: 256, depth: 3, sampler_steps: 4, steps: 3000, batch_size: 128, lr: 0.001}
  dagger: {rounds: 0, episodes: 32, steps: 1000, lr: 0.0003}   # rounds of expert-relabelled policy rollouts (0: none)
  demo_tail: 0
  # Task-B skills that also learn from episodes with fingers locked curled, as a mask leaves
  # them in a composite (docs/experiments.md, "locked fingers")
  lock: {skills: [OpenMicrowave], fraction: 0.75, curl: 0.8}
  threads: 1
  seed: 0                     # the evaluation episodes
  train_seed: -1              # demonstrations and training; -1: the same as seed

held_policy:
  # held states from rollouts of the frozen Task-A policies (after primitives; same layout as held_states)
  skills: [GraspBall, PickStick, PickCan, PourMug]
  attempts: 32                # randomized policy rollouts per skill (~0.3 CPU-s each with the test; study: 256)
  chunk_size: 8
  recheck: false              # held_states' fresh-model re-check of each stored state (doubles the test's cost)
  seed: 0

stabilize:
  # DexCompose's Task-A stabilizers with rsl-rl PPO (docs/experiments.md, "compose"), trained
  # before compose's Task-B residuals (the paper's order): shard k trains item k, one per Task A
  task_a: [GraspBall, PickStick, PickCan, PourMug]
  task_b: [OpenDoor, PushButton, OpenMicrowave, TurnOnSwitch]   # the pairs whose masks a stabilizer unites
  kinds: [stabilizer]          # the -Finger row's stabilizer_nofinger: study, full (its cost)
  num_shards: 4
  env: {beta: 0.15, episode_steps: 40, transition_steps: 10}
  # the default's budget: 384 steps each, a smoke run (docs/experiments.md, "compose")
  ppo: {num_envs: 8, num_steps_per_env: 16, iterations: 3, checkpoint_every: 3, hidden_dims: [64, 64]}
  seed: 0

compose:
  # DexCompose's Task-B and FullRes. residuals with rsl-rl PPO (docs/experiments.md, "compose"):
  # shard k trains item k: 16 Task-B residuals (each with its Task A's trained stabilizer
  # alongside), then 16 FullRes. (Task A major)
  task_a: [GraspBall, PickStick, PickCan, PourMug]
  task_b: [OpenDoor, PushButton, OpenMicrowave, TurnOnSwitch]
  kinds: [task_b, fullres]     # the -Finger row's task_b_nofinger: study, full (its cost)
  task_b_stabilizer: trained   # hold: q_hold on the preserved joints instead (the order before stabilize)
  num_shards: 32
  env: {beta_wrist_translation: 0.02, beta_wrist_rotation: 0.1, beta_fingers: 0.2, beta_fingers_full: 1.0, task_b_episode_steps: 40, transition_steps: 10, task_b_view: measured}
  # the default's budget: stabilize's 4 and these 32 in <= ~70 s wall on 2 cores: 384 steps
  # each, a smoke run (docs/experiments.md, "compose": 1.7-4.9 CPU-ms per step)
  task_b_ppo: {num_envs: 8, num_steps_per_env: 16, iterations: 3, checkpoint_every: 3, hidden_dims: [64, 64]}
  fullres: {num_envs: 8, num_steps_per_env: 16, iterations: 3, checkpoint_every: 3, hidden_dims: [64, 64]}
  budget_scale: {}             # PPO iterations x this on a Task B's pairs, every kind alike
  seed: 0

composite:
  # DexCompose's composite evaluation (docs/experiments.md, "composite"): every row in one
  # harness; rollouts per (pair, row) = seeds x rollouts_per_seed (the seed: 8 x 32 = 256);
  # the default's 2 per pair (32 per row over the 16 pairs) is its time budget (~60 s wall)
  methods: [frozen, decomp, fullres, ours_zs, ours, no_task_a, no_mask, no_trans]   # no_finger needs the stabilizer_nofinger and task_b_nofinger residuals, which the default does not train
  pairs: []                   # empty: every pair compose trained (16)
  seeds: 1
  rollouts_per_seed: 2
  chunk_size: 2               # rollouts per item (one Task A, its 4 pairs, every row)
  selectors:                  # the seed's four pairs, each selector's mask, Decomp. rows
    pairs: [GraspBall/OpenDoor, GraspBall/TurnOnSwitch, PickCan/OpenMicrowave, PourMug/TurnOnSwitch]
    kinds: [heuristic, task_aware, external]
    methods: [decomp]
    choices_file: assets/mask_choices/llm.json   # the external chooser (release's, an LLM's answers to the release prompts)
  mcap_methods: [frozen, ours]
  mcap_pairs: [GraspBall/OpenDoor, PourMug/TurnOnSwitch]
  num_shards: 1
  seed: 1000                  # evaluation seeds' base (their own stream; checked against every training seed)

profiles:
  study:
    # the seed studies' scale (docs/experiments.md): 72 rollouts per cell, 432 per method;
    # a training seed is `--set train.seed=N`
    train:
      num_shards: 7
      models: [tafonet, tafonet_no_cross, tafonet_no_shear, dexmove, contact, dexmove_no_force, dexmove_no_tactile]
      dexmove: {demos_per_object: 256}   # the default's 128 is for its time budget
    evaluate:
      # the closing tables: the test objects, the paper's 0-45 cm goals and time limit
      split: test
      methods: [closed_loop, closed_loop+refine, open_loop, wrist_only, no_cross_finger, no_shear, heuristic_force, no_desired_force, no_tactile, oracle_placement, scripted]
      episodes_per_cell: 72     # 12 per object per cell, 4 per (object, distance bin)
      goal_distance: [0.02, 0.45]
      max_time: 3.0
      time_per_meter: 20.0      # 12 s at 45 cm (the paper's completion: 8.3 / 10.9 / 12.4 s per bin)
      # conditions: 2 per object per cell (12 per object and condition), +1440 rollouts (+30 %)
      heavy_methods: [closed_loop, open_loop, wrist_only, no_cross_finger, no_shear, heuristic_force, no_desired_force, no_tactile]
      heavy_episodes_per_cell: 12
      noise_methods: [closed_loop, no_cross_finger, no_shear, heuristic_force]
      noise_episodes_per_cell: 12
    primitives:
      eval_episodes: 256
    held_policy: {attempts: 256, recheck: true}
    stabilize:
      kinds: [stabilizer, stabilizer_nofinger]   # + the -Finger row's
      num_shards: 8
      # 200k steps per stabilizer (docs/experiments.md, "compose")
      env: {episode_steps: 150, transition_steps: 25}
      ppo: {num_envs: 32, num_steps_per_env: 50, iterations: 125, checkpoint_every: 10, hidden_dims: [128, 128]}
    compose:
      kinds: [task_b, fullres, task_b_nofinger]   # + the -Finger row's
      num_shards: 48
      # ~2.1 h on 2 idle cores with stabilize at 100k steps per residual, measured (docs/experiments.md,
      # "The composite stage at study size"); ~3 h with the microwave's 3x below (estimated); Task B's own time limits
      env: {task_b_episode_steps: 0, transition_steps: 25}
      task_b_ppo: {num_envs: 32, num_steps_per_env: 50, iterations: 63, checkpoint_every: 10, hidden_dims: [128, 128]}
      fullres: {num_envs: 32, num_steps_per_env: 50, iterations: 63, checkpoint_every: 10, hidden_dims: [128, 128]}
      # the microwave pairs' residuals (Task-B, FullRes., -Finger alike) at 3x: 302k steps
      # (docs/experiments.md, "The Task-B reward's distance term": chosen on the development stream)
      budget_scale: {OpenMicrowave: 3}
    composite: {methods: [frozen, decomp, fullres, ours_zs, ours, no_finger, no_task_a, no_mask, no_trans], seeds: 8, rollouts_per_seed: 8, chunk_size: 8}   # 64 per (pair, row), the -Finger row too; docs/experiments.md "composite"
  full:
    decompose:
      source: ycb
      ycb_root: ../ycb          # the 88-object YCB download (see README)
      decimate_faces: 4000
      threshold: 0.04
    contacts:
      push_samples: 8100        # 176 objects (88 scans + their 1.25x copies) -> ~400k push rows at ~28 %: the paper's 412k
      repair_iters: 1           # push: 1.7x less CPU per accepted row than 8 (README, Contacts at full scale); 8100 samples keep the rows
      grasp_samples: 1024       # ~300 grasp rows per object at ~31 %; pinch demos start from <= 86 distinct ones (256 demos / 3 yaw bins)
      grasp_tries: 8            # 1.3x less CPU per accepted row than 16 (README, Profile cost)
      hold_samples: 1000        # with mode hold (contacts.modes): retention grasps for held_states with grasp_source contacts
      num_shards: 64
    synthesize:
      num_shards: 1000
      configs_per_object: 0
      distance: 0.5
      pushes_per_config: 1      # one accepted push per configuration, as in the paper
      attempts: 8
      augment_sigmas: [0.0, 0.001, 0.002, 0.003, 0.004]   # 412k configs x 5 -> ~2M trajectories
    held_states: {max_attempts: 5120, chunk_size: 64}   # ~4096 states per skill at 80-92 % success
    held_policy: {attempts: 5120, chunk_size: 64, recheck: true}   # as held_states' full max_attempts
    release: {trials_per_mask: 64, chunk_size: 256}
    train:
      num_shards: 7
      models: [tafonet, tafonet_no_cross, tafonet_no_shear, dexmove, contact, dexmove_no_force, dexmove_no_tactile]
      history: 8
      future: 8
      threads: 16
      tafonet: {d_model: 128, n_heads: 8, spatial_dim: 64, spatial_heads: 4, spatial_layers: 2, fusion_layers: 4, steps: 200000, batch_size: 256, lr: 0.0003}
      dexmove: {d_model: 256, n_heads: 8, encoder_layers: 4, decoder_layers: 4, sampler_steps: 10, demo_max_time: 10.0, demos_per_object: 256, steps: 300000, batch_size: 256, lr: 0.0003}
      contact: {n_points: 1024, point_width: 256, d_model: 256, n_blocks: 4, steps: 200000, batch_size: 256, lr: 0.0003, expert_placements: 64}
    evaluate: {methods: [closed_loop, closed_loop+refine, open_loop, wrist_only, no_cross_finger, no_shear, heuristic_force, no_desired_force, no_tactile, oracle_placement, scripted], split: test, episodes_per_cell: 30, goal_distance: [0.02, 0.45], max_time: 3.0, time_per_meter: 20.0, num_shards: 8, heavy_methods: [closed_loop, closed_loop+refine, open_loop, wrist_only, no_cross_finger, no_shear, heuristic_force, no_desired_force, no_tactile, oracle_placement, scripted], heavy_episodes_per_cell: 30, noise_methods: [closed_loop, no_cross_finger, no_shear, heuristic_force, no_desired_force], noise_episodes_per_cell: 30}   # the paper: 30 rollouts per cell, the conditions too
    stabilize:
      kinds: [stabilizer, stabilizer_nofinger]   # + the -Finger row's
      num_shards: 8
      # the seed's ~24.6M steps per Task-A skill (4096 envs x 24 steps x 250 iterations =
      # 24.58M); rsl-rl's usual dexterous-hand network
      env: {episode_steps: 150, transition_steps: 25}
      ppo: {num_envs: 4096, num_steps_per_env: 24, iterations: 250, checkpoint_every: 25, hidden_dims: [512, 256, 128]}
    compose:
      kinds: [task_b, fullres, task_b_nofinger]   # + the -Finger row's
      num_shards: 48
      # the same steps per Task-B / FullRes. residual as per stabilizer
      env: {task_b_episode_steps: 0, transition_steps: 25}
      task_b_ppo: {num_envs: 4096, num_steps_per_env: 24, iterations: 250, checkpoint_every: 25, hidden_dims: [512, 256, 128]}
      fullres: {num_envs: 4096, num_steps_per_env: 24, iterations: 250, checkpoint_every: 25, hidden_dims: [512, 256, 128]}
    composite: {methods: [frozen, decomp, fullres, ours_zs, ours, no_finger, no_task_a, no_mask, no_trans], seeds: 8, rollouts_per_seed: 32, chunk_size: 32, num_shards: 8}   # the seed: 32 x 8 seeds = 256 per pair
