<mujoco model="cspr_realistic">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <visual><global offwidth="1280" offheight="960"/></visual>
  <default>
    <tendon width="0.005" rgba="0.85 0.25 0.1 1"/>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <geom name="frame" type="cylinder" size="0.73 0.005" pos="0 0 0.06" rgba="0.5 0.5 0.5 0.25"/>
    <site name="B1" pos="0.5888972746 0.34 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <body name="pulley1" mocap="true" pos="0.5888972746 0.34 0">
      <geom name="pulley1" type="sphere" size="0.015" pos="0.015 0 0" rgba="0.6 0.6 0.65 1"/>
      <site name="pulley1_side" pos="-0.0009099025767 0 -0.01590990258" size="0.002" rgba="0 0 0 0"/>
    </body>
    <body name="drum1" pos="0.5888972746 0.34 1.5" gravcomp="1">
      <joint name="drum1" type="slide" axis="0 0 -1" range="-1.6 1.45"/>
      <inertial pos="0 0 0" mass="0.044" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="drum1" type="box" size="0.02 0.02 0.02" rgba="0.25 0.25 0.3 1" mass="0"/>
      <site name="drum1" size="0.003"/>
    </body>
    <site name="B2" pos="4.163799117e-17 0.68 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <body name="pulley2" mocap="true" pos="4.163799117e-17 0.68 0">
      <geom name="pulley2" type="sphere" size="0.015" pos="0.015 0 0" rgba="0.6 0.6 0.65 1"/>
      <site name="pulley2_side" pos="-0.0009099025767 0 -0.01590990258" size="0.002" rgba="0 0 0 0"/>
    </body>
    <body name="drum2" pos="4.163799117e-17 0.68 1.5" gravcomp="1">
      <joint name="drum2" type="slide" axis="0 0 -1" range="-1.6 1.45"/>
      <inertial pos="0 0 0" mass="0.044" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="drum2" type="box" size="0.02 0.02 0.02" rgba="0.25 0.25 0.3 1" mass="0"/>
      <site name="drum2" size="0.003"/>
    </body>
    <site name="B3" pos="-0.5888972746 0.34 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <body name="pulley3" mocap="true" pos="-0.5888972746 0.34 0">
      <geom name="pulley3" type="sphere" size="0.015" pos="0.015 0 0" rgba="0.6 0.6 0.65 1"/>
      <site name="pulley3_side" pos="-0.0009099025767 0 -0.01590990258" size="0.002" rgba="0 0 0 0"/>
    </body>
    <body name="drum3" pos="-0.5888972746 0.34 1.5" gravcomp="1">
      <joint name="drum3" type="slide" axis="0 0 -1" range="-1.6 1.45"/>
      <inertial pos="0 0 0" mass="0.044" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="drum3" type="box" size="0.02 0.02 0.02" rgba="0.25 0.25 0.3 1" mass="0"/>
      <site name="drum3" size="0.003"/>
    </body>
    <site name="B4" pos="-0.5888972746 -0.34 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <body name="pulley4" mocap="true" pos="-0.5888972746 -0.34 0">
      <geom name="pulley4" type="sphere" size="0.015" pos="0.015 0 0" rgba="0.6 0.6 0.65 1"/>
      <site name="pulley4_side" pos="-0.0009099025767 0 -0.01590990258" size="0.002" rgba="0 0 0 0"/>
    </body>
    <body name="drum4" pos="-0.5888972746 -0.34 1.5" gravcomp="1">
      <joint name="drum4" type="slide" axis="0 0 -1" range="-1.6 1.45"/>
      <inertial pos="0 0 0" mass="0.044" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="drum4" type="box" size="0.02 0.02 0.02" rgba="0.25 0.25 0.3 1" mass="0"/>
      <site name="drum4" size="0.003"/>
    </body>
    <site name="B5" pos="-1.249139735e-16 -0.68 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <body name="pulley5" mocap="true" pos="-1.249139735e-16 -0.68 0">
      <geom name="pulley5" type="sphere" size="0.015" pos="0.015 0 0" rgba="0.6 0.6 0.65 1"/>
      <site name="pulley5_side" pos="-0.0009099025767 0 -0.01590990258" size="0.002" rgba="0 0 0 0"/>
    </body>
    <body name="drum5" pos="-1.249139735e-16 -0.68 1.5" gravcomp="1">
      <joint name="drum5" type="slide" axis="0 0 -1" range="-1.6 1.45"/>
      <inertial pos="0 0 0" mass="0.044" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="drum5" type="box" size="0.02 0.02 0.02" rgba="0.25 0.25 0.3 1" mass="0"/>
      <site name="drum5" size="0.003"/>
    </body>
    <site name="B6" pos="0.5888972746 -0.34 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <body name="pulley6" mocap="true" pos="0.5888972746 -0.34 0">
      <geom name="pulley6" type="sphere" size="0.015" pos="0.015 0 0" rgba="0.6 0.6 0.65 1"/>
      <site name="pulley6_side" pos="-0.0009099025767 0 -0.01590990258" size="0.002" rgba="0 0 0 0"/>
    </body>
    <body name="drum6" pos="0.5888972746 -0.34 1.5" gravcomp="1">
      <joint name="drum6" type="slide" axis="0 0 -1" range="-1.6 1.45"/>
      <inertial pos="0 0 0" mass="0.044" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="drum6" type="box" size="0.02 0.02 0.02" rgba="0.25 0.25 0.3 1" mass="0"/>
      <site name="drum6" size="0.003"/>
    </body>
    <body name="platform" pos="0 0 -1.5">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="0.316" diaginertia="0.0011 0.0011 0.0016"/>
      <geom name="platform_plate" type="cylinder" size="0.1 0.004" pos="0 0 0.035" rgba="0.3 0.45 0.7 1" mass="0"/>
      <geom name="platform_cm" type="sphere" size="0.012" rgba="0.9 0.8 0.2 1" mass="0"/>
      <site name="A1" pos="6.123233996e-18 0.1 0.035" size="0.006" rgba="0.1 0.1 0.1 1"/>
      <site name="A2" pos="0.08660254038 -0.05 0.035" size="0.006" rgba="0.1 0.1 0.1 1"/>
      <site name="A3" pos="-0.08660254038 -0.05 0.035" size="0.006" rgba="0.1 0.1 0.1 1"/>
      <site name="A4" pos="-1.836970199e-17 0.1 0.035" size="0.006" rgba="0.1 0.1 0.1 1"/>
      <site name="A5" pos="0.08660254038 -0.05 0.035" size="0.006" rgba="0.1 0.1 0.1 1"/>
      <site name="A6" pos="-0.08660254038 -0.05 0.035" size="0.006" rgba="0.1 0.1 0.1 1"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cable1">
      <site site="drum1"/>
      <geom geom="pulley1" sidesite="pulley1_side"/>
      <site site="A1"/>
    </spatial>
    <spatial name="cable2">
      <site site="drum2"/>
      <geom geom="pulley2" sidesite="pulley2_side"/>
      <site site="A2"/>
    </spatial>
    <spatial name="cable3">
      <site site="drum3"/>
      <geom geom="pulley3" sidesite="pulley3_side"/>
      <site site="A3"/>
    </spatial>
    <spatial name="cable4">
      <site site="drum4"/>
      <geom geom="pulley4" sidesite="pulley4_side"/>
      <site site="A4"/>
    </spatial>
    <spatial name="cable5">
      <site site="drum5"/>
      <geom geom="pulley5" sidesite="pulley5_side"/>
      <site site="A5"/>
    </spatial>
    <spatial name="cable6">
      <site site="drum6"/>
      <geom geom="pulley6" sidesite="pulley6_side"/>
      <site site="A6"/>
    </spatial>
  </tendon>
  <actuator>
    <general name="cable1" tendon="cable1" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1000 0"/>
    <general name="cable2" tendon="cable2" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1000 0"/>
    <general name="cable3" tendon="cable3" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1000 0"/>
    <general name="cable4" tendon="cable4" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1000 0"/>
    <general name="cable5" tendon="cable5" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1000 0"/>
    <general name="cable6" tendon="cable6" gaintype="fixed" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1000 0"/>
    <motor name="drum1" joint="drum1" gear="-1"/>
    <motor name="drum2" joint="drum2" gear="-1"/>
    <motor name="drum3" joint="drum3" gear="-1"/>
    <motor name="drum4" joint="drum4" gear="-1"/>
    <motor name="drum5" joint="drum5" gear="-1"/>
    <motor name="drum6" joint="drum6" gear="-1"/>
  </actuator>
</mujoco>
