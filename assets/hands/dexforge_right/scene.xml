<!-- Stand-alone viewing scene for dexforge_right (the pipeline builds its scenes with
     stages.sim.scene.build_scene instead). -->
<mujoco model="dexforge_right_scene">
  <include file="dexforge_right.xml"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <statistic center="0.1 0 0.05" extent="0.4"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"/>
  </asset>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" pos="0 0 -0.3" size="0 0 0.05" type="plane" material="groundplane"/>
  </worldbody>
</mujoco>
