# Hand spec of MuJoCo Menagerie's Shadow Hand E3M5, right (Apache-2.0; not shipped with dexforge).
# The model is read from where you keep it: set DEXFORGE_SHARED to the folder that holds
# hands/menagerie_shadow_hand/ (default: the `shared` folder beside this repository), or put the
# path to your right_hand.xml here. See docs/bring_your_hand.md.
name: menagerie_shadow_right
mjcf: ${DEXFORGE_SHARED}/hands/menagerie_shadow_hand/right_hand.xml
side: right
root_body: rh_forearm          # no 6-DoF wrist in the MJCF: the scene mounts the hand
palm_body: rh_palm
mount:
  # mounted at the palm, not the forearm: the 3 kg forearm and the hand's own wrist (WRJ2 on
  # rh_wrist, WRJ1 on rh_palm, 5-10 N m position actuators) are dropped, so the mounted wrist
  # carries 0.69 kg rigidly, as it carries dexforge's 1.16 kg hand. Mounted at the forearm
  # (3.8 kg) the wrist lagged its push targets by 12-21 mm (dexforge: 8-10 mm), the hand's own
  # wrist gave up to 6 deg under a push, and 0 of 12 synthesize configurations pushed the can.
  # The palm origin at the wrist origin, fingers along +z, palm facing -y, as in dexforge's
  # hands (the palm frame already is that frame)
  body: rh_palm
  pos: [0.0, 0.0, 0.0]
  quat: [1.0, 0.0, 0.0, 0.0]
fingers:
  # J1 + J2 of ff, mf, rf and lf are one tendon actuator (rh_A_xxJ0): list it under the finger
  - name: ff
    joints: [rh_FFJ4, rh_FFJ3, rh_FFJ2, rh_FFJ1]
    actuators: [rh_A_FFJ4, rh_A_FFJ3, rh_A_FFJ0]
    tip_body: rh_ffdistal
    pad_site: ffpad_site
    # the MJCF has no pad sites: one on the distal link's palmar (-y) surface, pad x along the
    # finger (+z), pad z out of the pad (-y)
    pad_pos: [0.0, -0.0068, 0.018]
    pad_quat: [0.5, 0.5, -0.5, 0.5]
  - name: mf
    joints: [rh_MFJ4, rh_MFJ3, rh_MFJ2, rh_MFJ1]
    actuators: [rh_A_MFJ4, rh_A_MFJ3, rh_A_MFJ0]
    tip_body: rh_mfdistal
    pad_site: mfpad_site
    pad_pos: [0.0, -0.0068, 0.018]
    pad_quat: [0.5, 0.5, -0.5, 0.5]
  - name: rf
    joints: [rh_RFJ4, rh_RFJ3, rh_RFJ2, rh_RFJ1]
    actuators: [rh_A_RFJ4, rh_A_RFJ3, rh_A_RFJ0]
    tip_body: rh_rfdistal
    pad_site: rfpad_site
    pad_pos: [0.0, -0.0068, 0.018]
    pad_quat: [0.5, 0.5, -0.5, 0.5]
  - name: lf
    joints: [rh_LFJ5, rh_LFJ4, rh_LFJ3, rh_LFJ2, rh_LFJ1]
    actuators: [rh_A_LFJ5, rh_A_LFJ4, rh_A_LFJ3, rh_A_LFJ0]
    tip_body: rh_lfdistal
    pad_site: lfpad_site
    pad_pos: [0.0, -0.0068, 0.018]
    pad_quat: [0.5, 0.5, -0.5, 0.5]
  - name: th
    joints: [rh_THJ5, rh_THJ4, rh_THJ3, rh_THJ2, rh_THJ1]
    tip_body: rh_thdistal
    pad_site: thpad_site
    pad_pos: [0.0, -0.008, 0.02]
    pad_quat: [0.5, 0.5, -0.5, 0.5]
thumb: th
poses:
  open: {rh_THJ4: 0.35}
  neutral:
    {rh_FFJ3: 0.35, rh_FFJ2: 0.35, rh_FFJ1: 0.25, rh_MFJ3: 0.35, rh_MFJ2: 0.35, rh_MFJ1: 0.25,
     rh_RFJ3: 0.35, rh_RFJ2: 0.35, rh_RFJ1: 0.25, rh_LFJ5: 0.2, rh_LFJ3: 0.35, rh_LFJ2: 0.35,
     rh_LFJ1: 0.25, rh_THJ5: 0.5, rh_THJ4: 0.8, rh_THJ2: 0.2, rh_THJ1: 0.3}
control:
  # Menagerie's finger position actuators are 2-4x weaker than dexforge's (kp 0.5-1 vs 1-3,
  # force limits 1 N m): scaled to hold what the stages grasp
  kp_scale: 3.0
  force_scale: 2.0
seeds:
  # PickCan's IK seeds ("can" layout) with the pads higher on the can (fractions of its half
  # height, finger order): with the layout's 0.3 the can swings 30-36 deg about the thumb-little
  # finger pinch while lifting (Menagerie's J1+J2 share one tendon, so a pad pushed back curls the
  # distal link in and the first and middle fingers, which resist the swing, press 0.5-4 N
  # against dexforge's 3-14 N) and 13/16 lifts fail; at 0.6 the distal links close over the
  # upper rim and the can rises with the hand
  can: {height: [0.6, 0.6, 0.6, 0.4, 0.6]}
  # PickStick's pinch ("stick_pinch": ff, mf and th on a lying 18 mm marker): the pads on the
  # stick's equator (height 0 rad) and 2 mm off it (the stage's standoff is 6 mm). With the
  # layout's 6 mm the skill's 0.1 rad squeeze only just closes the gap on this hand (actuator
  # errors at hold 0.003-0.03 rad against dexforge's 0.01-0.04, each joint with 0.01 N m of
  # friction loss): the pads press 0.15-0.5 N (dexforge: 0.4-2 N), the stick slips out under
  # the 0.08 N disturbance pushes and 1/64 held states pass (47 fail +x); at 2 mm 51/64 pass
  # (dexforge_right: 56/64), the pads pressing 0.5-1.6 N
  stick_pinch: {height: [0.0, 0.0, 0.0, 0.0, 0.0], standoff: [0.002, 0.002, 0.002, 0.002, 0.002]}
