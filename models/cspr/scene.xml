<mujoco model="cspr scene">
  <include file="cspr.xml"/>
  <statistic center="0 0 -1.2" extent="2.6"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.35 0.35 0.35" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="120" elevation="-20"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" pos="0 0 -3" type="plane" material="groundplane"/>
    <camera name="front" pos="0 -4.8 -0.6" xyaxes="1.0000 -0.0000 0.0000 0.0000 0.1036 0.9946"/>
    <camera name="oblique" pos="2.6 -3.4 0.2" xyaxes="0.7944 0.6075 -0.0000 -0.1765 0.2309 0.9568"/>
    <camera name="top" pos="0 0 4.0" xyaxes="1 0 0 0 1 0"/>
    <body name="reference" mocap="true" pos="0 0 -1.5">
      <geom name="reference" type="cylinder" size="0.1 0.004" pos="0 0 0" rgba="0.2 0.9 0.3 0.35"/>
    </body>
  </worldbody>
</mujoco>
