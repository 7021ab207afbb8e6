<!-- A robot of one's own for rap's robot-file example: a sled on the floor (slides in x, can hop in z) carrying a
     pole on a hinge. One motor pushes the sled, one tilts the pole. Its runner's friction with the floor is what
     the friction grid and holdouts change; the sled body's mass is what the mass axis scales. -->
<mujoco model="sled">
  <option timestep="0.01"/>
  <worldbody>
    <geom name="floor" type="plane" size="50 2 0.1" friction="1 0.005 0.0001"/>
    <body name="sled" pos="0 0 0.1">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <joint name="lift" type="slide" axis="0 0 1"/>
      <geom name="runner" type="box" size="0.2 0.1 0.1" mass="2"/>
      <body name="arm" pos="0 0 0.1">
        <joint name="swing" type="hinge" axis="0 1 0" range="-60 60" limited="true" damping="0.05"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 0.4" size="0.03" mass="0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slide" gear="20" ctrlrange="-1 1"/>
    <motor name="tilt" joint="swing" gear="0.3" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
