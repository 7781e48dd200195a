<mujoco model="jackal">
  <compiler angle="radian" autolimits="true"/>

  <!-- implicitfast keeps stiff wheel velocity servos stable at 2 ms; elliptic cones give
       isotropic sliding friction for the skid. -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="1"/>

  <default>
    <default class="jackal">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <!-- Collision shapes that sense obstacles: never the floor (bit 1 only). -->
      <default class="hull">
        <geom contype="2" conaffinity="2" group="3" density="0"/>
      </default>
      <!-- The traction point: a sphere touches the floor in one contact, free of cylinder edge
           chatter, and only the floor (bit 0). priority makes the tyre's friction the contact's
           friction whatever the floor says, so traction is randomised in one place. A soft
           solref stands in for tyre compliance and shares the load over all four wheels. -->
      <default class="tyre">
        <geom type="sphere" size="0.098" contype="1" conaffinity="0" group="3" density="0"
              priority="1" friction="0.6 0.005 0.0001" condim="3" solref="0.03 1"
              solimp="0.9 0.95 0.002"/>
      </default>
      <default class="wheel">
        <joint type="hinge" axis="0 1 0" damping="0.01" armature="0.001"/>
      </default>
      <default class="drive">
        <velocity kv="20" ctrlrange="-20.4082 20.4082" forcerange="-4 4"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="jackal" pos="0 0 0.0635">
      <freejoint name="root"/>
      <inertial pos="0.012 0.002 0.067" mass="16.523" diaginertia="0.3136 0.3922 0.4485"/>
      <geom name="chassis" class="hull" type="box" size="0.21 0.155 0.092" pos="0 0 0.092"
            conaffinity="3"/>
      <geom name="chassis_visual" class="visual" type="box" size="0.21 0.155 0.092" pos="0 0 0.092"
            rgba="0.15 0.15 0.15 1"/>
      <geom name="top_plate_visual" class="visual" type="box" size="0.19 0.14 0.006"
            pos="0 0 0.19" rgba="0.85 0.75 0.1 1"/>
      <site name="imu" pos="0 0 0.092" size="0.01"/>
      <camera name="front" pos="0.252 0 0.203" xyaxes="0 -1 0 0.0 0 1" fovy="70"/>
      <geom name="camera_visual" class="visual" type="box" size="0.02 0.04 0.015"
            pos="0.24 0 0.203" rgba="0.1 0.1 0.1 1"/>

      <body name="front_left_wheel_link" pos="0.131 0.1878 0.0345">
        <inertial pos="0 0 0" mass="0.477" diaginertia="0.0013 0.0024 0.0013"/>
        <joint name="front_left_wheel" class="wheel"/>
        <geom name="front_left_tyre" class="tyre"/>
        <geom name="front_left_hull" class="hull" type="cylinder" size="0.098 0.02" zaxis="0 1 0"/>
        <geom class="visual" type="cylinder" size="0.098 0.02" zaxis="0 1 0" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="front_right_wheel_link" pos="0.131 -0.1878 0.0345">
        <inertial pos="0 0 0" mass="0.477" diaginertia="0.0013 0.0024 0.0013"/>
        <joint name="front_right_wheel" class="wheel"/>
        <geom name="front_right_tyre" class="tyre"/>
        <geom name="front_right_hull" class="hull" type="cylinder" size="0.098 0.02" zaxis="0 1 0"/>
        <geom class="visual" type="cylinder" size="0.098 0.02" zaxis="0 1 0" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="rear_left_wheel_link" pos="-0.131 0.1878 0.0345">
        <inertial pos="0 0 0" mass="0.477" diaginertia="0.0013 0.0024 0.0013"/>
        <joint name="rear_left_wheel" class="wheel"/>
        <geom name="rear_left_tyre" class="tyre"/>
        <geom name="rear_left_hull" class="hull" type="cylinder" size="0.098 0.02" zaxis="0 1 0"/>
        <geom class="visual" type="cylinder" size="0.098 0.02" zaxis="0 1 0" rgba="0.05 0.05 0.05 1"/>
      </body>
      <body name="rear_right_wheel_link" pos="-0.131 -0.1878 0.0345">
        <inertial pos="0 0 0" mass="0.477" diaginertia="0.0013 0.0024 0.0013"/>
        <joint name="rear_right_wheel" class="wheel"/>
        <geom name="rear_right_tyre" class="tyre"/>
        <geom name="rear_right_hull" class="hull" type="cylinder" size="0.098 0.02" zaxis="0 1 0"/>
        <geom class="visual" type="cylinder" size="0.098 0.02" zaxis="0 1 0" rgba="0.05 0.05 0.05 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="front_left_wheel" class="drive" joint="front_left_wheel"/>
    <velocity name="front_right_wheel" class="drive" joint="front_right_wheel"/>
    <velocity name="rear_left_wheel" class="drive" joint="rear_left_wheel"/>
    <velocity name="rear_right_wheel" class="drive" joint="rear_right_wheel"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <velocimeter name="imu_vel" site="imu"/>
  </sensor>
</mujoco>
