<mujoco model="jackal scene">
  <include file="jackal.xml"/>

  <statistic center="0 0 0.2" extent="2"/>

  <visual>
    <global offwidth="96" offheight="96"/>
    <quality offsamples="0" shadowsize="0"/>
    <headlight diffuse="0.4 0.4 0.4" ambient="0.3 0.3 0.3"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.47 0.5" rgb2="0.3 0.32 0.35"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.2 0.3 0.4"
             width="64" height="64"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0.2 0.1 -1" directional="true" castshadow="false"/>
    <!-- Floor only: contype 1 meets the tyres and the chassis; its coarse render grid keeps
         CPU rendering cheap. -->
    <geom name="floor" type="plane" size="20 20 5" material="grid" contype="1" conaffinity="1"/>
    <!-- Landmarks so that the camera has something to see along the scripted path. -->
    <geom name="post_a" type="box" size="0.2 0.2 0.5" pos="3 0.8 0.5" rgba="0.8 0.2 0.2 1" contype="2" conaffinity="2"/>
    <geom name="post_b" type="cylinder" size="0.25 0.6" pos="4 -1.5 0.6" rgba="0.2 0.6 0.9 1" contype="2" conaffinity="2"/>
    <geom name="post_c" type="box" size="0.3 0.3 0.3" pos="6 1.5 0.3" rgba="0.2 0.8 0.3 1" contype="2" conaffinity="2"/>
  </worldbody>
</mujoco>
