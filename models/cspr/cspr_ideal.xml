<mujoco model="cspr_ideal">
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
    <site name="B2" pos="4.163799117e-17 0.68 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <site name="B3" pos="-0.5888972746 0.34 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <site name="B4" pos="-0.5888972746 -0.34 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <site name="B5" pos="-1.249139735e-16 -0.68 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
    <site name="B6" pos="0.5888972746 -0.34 0" size="0.008" rgba="0.1 0.1 0.1 1"/>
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
      <site site="B1"/>
      <site site="A1"/>
    </spatial>
    <spatial name="cable2">
      <site site="B2"/>
      <site site="A2"/>
    </spatial>
    <spatial name="cable3">
      <site site="B3"/>
      <site site="A3"/>
    </spatial>
    <spatial name="cable4">
      <site site="B4"/>
      <site site="A4"/>
    </spatial>
    <spatial name="cable5">
      <site site="B5"/>
      <site site="A5"/>
    </spatial>
    <spatial name="cable6">
      <site site="B6"/>
      <site site="A6"/>
    </spatial>
  </tendon>
  <actuator>
    <motor name="tension1" tendon="cable1" gear="-1"/>
    <motor name="tension2" tendon="cable2" gear="-1"/>
    <motor name="tension3" tendon="cable3" gear="-1"/>
    <motor name="tension4" tendon="cable4" gear="-1"/>
    <motor name="tension5" tendon="cable5" gear="-1"/>
    <motor name="tension6" tendon="cable6" gear="-1"/>
  </actuator>
</mujoco>
