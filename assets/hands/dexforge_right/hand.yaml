# Hand spec of dexforge_right (see stages/sim/hand_spec.py for the schema).
name: dexforge_right
mjcf: dexforge_right.xml
side: right
root_body: wrist
palm_body: palm
wrist:
  # tx, ty, tz [m] along world axes, then rx, ry, rz [rad] (intrinsic x-y-z) about the wrist
  joints: [wrist_tx, wrist_ty, wrist_tz, wrist_rx, wrist_ry, wrist_rz]
fingers:
  - {name: ff, joints: [FFJ4, FFJ3, FFJ2, FFJ1], tip_body: ffdistal, pad_site: ffpad_site}
  - {name: mf, joints: [MFJ4, MFJ3, MFJ2, MFJ1], tip_body: mfdistal, pad_site: mfpad_site}
  - {name: rf, joints: [RFJ4, RFJ3, RFJ2, RFJ1], tip_body: rfdistal, pad_site: rfpad_site}
  - {name: lf, joints: [LFJ5, LFJ4, LFJ3, LFJ2, LFJ1], tip_body: lfdistal, pad_site: lfpad_site}
  - {name: th, joints: [THJ5, THJ4, THJ3, THJ2, THJ1], tip_body: thdistal, pad_site: thpad_site}
thumb: th   # the finger the others oppose (listed last)
poses:
  # fingers straight, thumb abducted away from the palm
  open: {THJ4: 0.35}
  # relaxed half-curl, thumb rotated toward the fingers
  neutral:
    {FFJ3: 0.35, FFJ2: 0.35, FFJ1: 0.25, MFJ3: 0.35, MFJ2: 0.35, MFJ1: 0.25,
     RFJ3: 0.35, RFJ2: 0.35, RFJ1: 0.25, LFJ5: 0.2, LFJ3: 0.35, LFJ2: 0.35, LFJ1: 0.25,
     THJ5: 0.5, THJ4: 0.8, THJ2: 0.2, THJ1: 0.3}
pad:
  half_size: [0.0085, 0.0058]   # marker grid half extents along pad x (to tip), y [m]
  row_counts: [6, 5, 6, 5, 6, 5]  # hexagonal grid, 33 markers
  contact_radius: 0.012         # tangential reach of one contact [m]
  max_shear: 0.002              # marker displacement before the pad slips [m]
