<!--
  dexforge_right: a Shadow-compatible right hand built from primitives by the dexforge project.
  Kinematics follow the Shadow Dexterous Hand E published dimensions and joint ranges; joint names
  follow the Shadow convention. Fingers point along +z of the palm frame, the palm faces -y.
  A 6-DoF actuated wrist (3 slides + 3 hinges, world-aligned axes) carries the palm, which is
  rotated so that the palm faces down (-z) and the fingers point along +x at zero wrist pose.
  See README.md for the derivation and CHANGELOG.md for history.
-->
<mujoco model="dexforge_right">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="dexforge">
      <joint type="hinge" axis="1 0 0" damping="0.01" armature="0.0005" solreflimit="0.005 1"/>
      <position kp="1.0" dampratio="1" inheritrange="1"/>
      <!-- hand links: contype bit 2 (hand) + bit 4 (self); conaffinity 1 (world, objects).
           Links therefore collide with the table and objects but not with each other. -->
      <geom contype="6" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"
            solref="0.004 1" solimp="0.9 0.95 0.001" rgba="0.25 0.25 0.28 1"/>
      <site group="4" rgba="1 0.3 0.3 1"/>
      <default class="tip">
        <!-- fingertips also accept bit 4, so a tip touches other links, tips and the palm -->
        <geom conaffinity="5" rgba="0.35 0.35 0.4 1"/>
      </default>
      <default class="pad">
        <geom type="box" conaffinity="5" rgba="0.85 0.55 0.2 1"/>
        <site type="box" group="4" rgba="0.9 0.2 0.2 0.5"/>
      </default>
      <default class="wrist_slide">
        <joint type="slide" damping="5" armature="0.05" range="-0.5 0.5"/>
        <position kp="1500" dampratio="1" forcerange="-80 80"/>
      </default>
      <default class="wrist_hinge">
        <joint type="hinge" damping="0.2" armature="0.005" range="-3.1416 3.1416"/>
        <position kp="60" dampratio="1" forcerange="-15 15"/>
      </default>
      <default class="j4">
        <joint axis="0 -1 0" range="-0.349 0.349"/>
        <position kp="2.0" forcerange="-1.5 1.5"/>
      </default>
      <default class="j3">
        <joint range="-0.262 1.571"/>
        <position kp="3.0" forcerange="-2.0 2.0"/>
      </default>
      <default class="j2">
        <joint range="0 1.571"/>
        <position kp="2.0" forcerange="-1.5 1.5"/>
      </default>
      <default class="j1">
        <joint range="0 1.571"/>
        <position kp="1.0" forcerange="-1.0 1.0"/>
      </default>
      <default class="thj">
        <position kp="2.0" forcerange="-2.0 2.0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="wrist" childclass="dexforge" gravcomp="1">
      <joint name="wrist_tx" class="wrist_slide" axis="1 0 0"/>
      <joint name="wrist_ty" class="wrist_slide" axis="0 1 0"/>
      <joint name="wrist_tz" class="wrist_slide" axis="0 0 1"/>
      <joint name="wrist_rx" class="wrist_hinge" axis="1 0 0"/>
      <joint name="wrist_ry" class="wrist_hinge" axis="0 1 0"/>
      <joint name="wrist_rz" class="wrist_hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="5e-5 5e-5 5e-5"/>
      <!-- palm frame: fingers along +x, palm normal (-y of the palm frame) along world -z -->
      <body name="palm" quat="0.5 0.5 0.5 0.5" gravcomp="1">
        <geom name="palm_col" type="box" size="0.032 0.0111 0.038" pos="0.011 0 0.050" mass="0.28"/>
        <geom name="palm_base_col" type="box" size="0.026 0.0111 0.012" pos="0.006 0 0.012"
              mass="0.04"/>
        <site name="palm_center" pos="0.011 -0.0111 0.050" quat="0.5 0.5 -0.5 0.5"/>

        <!-- first finger (index) -->
        <body name="ffknuckle" pos="0.033 0 0.095" gravcomp="1">
          <joint name="FFJ4" class="j4"/>
          <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
          <body name="ffproximal" gravcomp="1">
            <joint name="FFJ3" class="j3"/>
            <geom name="ffproximal_col" type="capsule" fromto="0 0 0.004 0 0 0.041" size="0.0095"
                  mass="0.030"/>
            <body name="ffmiddle" pos="0 0 0.045" gravcomp="1">
              <joint name="FFJ2" class="j2"/>
              <geom name="ffmiddle_col" type="capsule" fromto="0 0 0.003 0 0 0.022" size="0.009"
                    mass="0.017"/>
              <body name="ffdistal" pos="0 0 0.025" gravcomp="1">
                <joint name="FFJ1" class="j1"/>
                <geom name="ffdistal_col" class="tip" type="capsule" fromto="0 0 0.003 0 0 0.018"
                      size="0.0085" mass="0.010"/>
                <geom name="ffpad" class="pad" size="0.0065 0.0025 0.0095" pos="0 -0.0065 0.0125"
                      mass="0.002"/>
                <site name="ffpad_site" pos="0 -0.009 0.0125" quat="0.5 0.5 -0.5 0.5"/>
                <site name="fftip" pos="0 0 0.0265"/>
              </body>
            </body>
          </body>
        </body>

        <!-- middle finger -->
        <body name="mfknuckle" pos="0.011 0 0.099" gravcomp="1">
          <joint name="MFJ4" class="j4"/>
          <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
          <body name="mfproximal" gravcomp="1">
            <joint name="MFJ3" class="j3"/>
            <geom name="mfproximal_col" type="capsule" fromto="0 0 0.004 0 0 0.041" size="0.0095"
                  mass="0.030"/>
            <body name="mfmiddle" pos="0 0 0.045" gravcomp="1">
              <joint name="MFJ2" class="j2"/>
              <geom name="mfmiddle_col" type="capsule" fromto="0 0 0.003 0 0 0.022" size="0.009"
                    mass="0.017"/>
              <body name="mfdistal" pos="0 0 0.025" gravcomp="1">
                <joint name="MFJ1" class="j1"/>
                <geom name="mfdistal_col" class="tip" type="capsule" fromto="0 0 0.003 0 0 0.018"
                      size="0.0085" mass="0.010"/>
                <geom name="mfpad" class="pad" size="0.0065 0.0025 0.0095" pos="0 -0.0065 0.0125"
                      mass="0.002"/>
                <site name="mfpad_site" pos="0 -0.009 0.0125" quat="0.5 0.5 -0.5 0.5"/>
                <site name="mftip" pos="0 0 0.0265"/>
              </body>
            </body>
          </body>
        </body>

        <!-- ring finger: abduction axis mirrored (Shadow convention) -->
        <body name="rfknuckle" pos="-0.011 0 0.095" gravcomp="1">
          <joint name="RFJ4" class="j4" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
          <body name="rfproximal" gravcomp="1">
            <joint name="RFJ3" class="j3"/>
            <geom name="rfproximal_col" type="capsule" fromto="0 0 0.004 0 0 0.041" size="0.0095"
                  mass="0.030"/>
            <body name="rfmiddle" pos="0 0 0.045" gravcomp="1">
              <joint name="RFJ2" class="j2"/>
              <geom name="rfmiddle_col" type="capsule" fromto="0 0 0.003 0 0 0.022" size="0.009"
                    mass="0.017"/>
              <body name="rfdistal" pos="0 0 0.025" gravcomp="1">
                <joint name="RFJ1" class="j1"/>
                <geom name="rfdistal_col" class="tip" type="capsule" fromto="0 0 0.003 0 0 0.018"
                      size="0.0085" mass="0.010"/>
                <geom name="rfpad" class="pad" size="0.0065 0.0025 0.0095" pos="0 -0.0065 0.0125"
                      mass="0.002"/>
                <site name="rfpad_site" pos="0 -0.009 0.0125" quat="0.5 0.5 -0.5 0.5"/>
                <site name="rftip" pos="0 0 0.0265"/>
              </body>
            </body>
          </body>
        </body>

        <!-- little finger, on a metacarpal that cups the palm (LFJ5) -->
        <body name="lfmetacarpal" pos="-0.033 0 0.02071" gravcomp="1">
          <joint name="LFJ5" axis="0.573576 0 0.819152" range="0 0.785"/>
          <geom name="lfmetacarpal_col" type="box" size="0.0105 0.0111 0.026" pos="0.001 0 0.035"
                mass="0.030"/>
          <body name="lfknuckle" pos="0 0 0.06579" gravcomp="1">
            <joint name="LFJ4" class="j4" axis="0 1 0"/>
            <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
            <body name="lfproximal" gravcomp="1">
              <joint name="LFJ3" class="j3"/>
              <geom name="lfproximal_col" type="capsule" fromto="0 0 0.004 0 0 0.041"
                    size="0.0095" mass="0.030"/>
              <body name="lfmiddle" pos="0 0 0.045" gravcomp="1">
                <joint name="LFJ2" class="j2"/>
                <geom name="lfmiddle_col" type="capsule" fromto="0 0 0.003 0 0 0.022" size="0.009"
                      mass="0.017"/>
                <body name="lfdistal" pos="0 0 0.025" gravcomp="1">
                  <joint name="LFJ1" class="j1"/>
                  <geom name="lfdistal_col" class="tip" type="capsule"
                        fromto="0 0 0.003 0 0 0.018" size="0.0085" mass="0.010"/>
                  <geom name="lfpad" class="pad" size="0.0065 0.0025 0.0095"
                        pos="0 -0.0065 0.0125" mass="0.002"/>
                  <site name="lfpad_site" pos="0 -0.009 0.0125" quat="0.5 0.5 -0.5 0.5"/>
                  <site name="lftip" pos="0 0 0.0265"/>
                </body>
              </body>
            </body>
          </body>
        </body>

        <!-- thumb: base tilted 45 deg about the palm y axis -->
        <body name="thbase" pos="0.034 -0.00858 0.029" quat="0.92388 0 0.382683 0" gravcomp="1">
          <joint name="THJ5" axis="0 0 -1" range="-1.047 1.047"/>
          <inertial pos="0 0 0" mass="0.010" diaginertia="1.6e-7 1.6e-7 1.6e-7"/>
          <body name="thproximal" gravcomp="1">
            <joint name="THJ4" range="0 1.222"/>
            <geom name="thproximal_col" type="capsule" fromto="0 0 0.004 0 0 0.034" size="0.011"
                  mass="0.040"/>
            <body name="thhub" pos="0 0 0.038" gravcomp="1">
              <joint name="THJ3" range="-0.209 0.209"/>
              <inertial pos="0 0 0" mass="0.005" diaginertia="1e-7 1e-7 1e-7"/>
              <body name="thmiddle" gravcomp="1">
                <joint name="THJ2" axis="0 -1 0" range="-0.698 0.698"/>
                <geom name="thmiddle_col" type="capsule" fromto="0 0 0.004 0 0 0.028" size="0.010"
                      mass="0.020"/>
                <body name="thdistal" pos="0 0 0.032" gravcomp="1">
                  <joint name="THJ1" axis="0 -1 0" range="-0.262 1.571"/>
                  <geom name="thdistal_col" class="tip" type="capsule"
                        fromto="0 0 0.003 0 0 0.019" size="0.009" mass="0.013"/>
                  <geom name="thpad" class="pad" size="0.0025 0.0065 0.0095"
                        pos="-0.007 0 0.0135" mass="0.003"/>
                  <site name="thpad_site" pos="-0.0095 0 0.0135" quat="0.707107 0 -0.707107 0"/>
                  <site name="thtip" pos="0 0 0.028"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- the thumb base sits inside the palm and the metacarpal beside it -->
    <exclude body1="palm" body2="thproximal"/>
    <exclude body1="palm" body2="lfproximal"/>
  </contact>

  <actuator>
    <position name="A_wrist_tx" joint="wrist_tx" class="wrist_slide"/>
    <position name="A_wrist_ty" joint="wrist_ty" class="wrist_slide"/>
    <position name="A_wrist_tz" joint="wrist_tz" class="wrist_slide"/>
    <position name="A_wrist_rx" joint="wrist_rx" class="wrist_hinge"/>
    <position name="A_wrist_ry" joint="wrist_ry" class="wrist_hinge"/>
    <position name="A_wrist_rz" joint="wrist_rz" class="wrist_hinge"/>
    <position name="A_FFJ4" joint="FFJ4" class="j4"/>
    <position name="A_FFJ3" joint="FFJ3" class="j3"/>
    <position name="A_FFJ2" joint="FFJ2" class="j2"/>
    <position name="A_FFJ1" joint="FFJ1" class="j1"/>
    <position name="A_MFJ4" joint="MFJ4" class="j4"/>
    <position name="A_MFJ3" joint="MFJ3" class="j3"/>
    <position name="A_MFJ2" joint="MFJ2" class="j2"/>
    <position name="A_MFJ1" joint="MFJ1" class="j1"/>
    <position name="A_RFJ4" joint="RFJ4" class="j4"/>
    <position name="A_RFJ3" joint="RFJ3" class="j3"/>
    <position name="A_RFJ2" joint="RFJ2" class="j2"/>
    <position name="A_RFJ1" joint="RFJ1" class="j1"/>
    <position name="A_LFJ5" joint="LFJ5" class="thj"/>
    <position name="A_LFJ4" joint="LFJ4" class="j4"/>
    <position name="A_LFJ3" joint="LFJ3" class="j3"/>
    <position name="A_LFJ2" joint="LFJ2" class="j2"/>
    <position name="A_LFJ1" joint="LFJ1" class="j1"/>
    <position name="A_THJ5" joint="THJ5" class="thj"/>
    <position name="A_THJ4" joint="THJ4" class="thj"/>
    <position name="A_THJ3" joint="THJ3" class="thj"/>
    <position name="A_THJ2" joint="THJ2" class="thj"/>
    <position name="A_THJ1" joint="THJ1" class="j1"/>
  </actuator>
</mujoco>
