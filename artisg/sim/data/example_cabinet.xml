<!-- A small user scene for ArtiSG: a cabinet with a hinged door and a drawer (see docs/user_scenes.md). -->
<mujoco model="example_cabinet">
  <compiler angle="radian"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.4 0.4 0.4"/>
  </visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" width="256" height="256" rgb1="0.75 0.72 0.66"
             rgb2="0.62 0.6 0.55" mark="random" random="0.02" markrgb="0.3 0.3 0.3"/>
    <material name="floor" texture="floor" texrepeat="4 4" texuniform="true"/>
    <texture name="wood" type="cube" builtin="flat" width="128" height="128" rgb1="0.7 0.52 0.33" rgb2="0.7 0.52 0.33"
             mark="random" random="0.05" markrgb="0.45 0.32 0.2"/>
    <material name="wood" texture="wood"/>
    <material name="metal" rgba="0.78 0.79 0.8 1" specular="0.8" shininess="0.8"/>
  </asset>
  <worldbody>
    <light name="key" pos="0 -1.5 2.5" dir="0 0.5 -1" directional="true" castshadow="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" material="floor"/>
    <!-- Object frame: front faces -y. -->
    <body name="cabinet" pos="0 0 0">
      <geom name="carcass_left" type="box" size="0.009 0.25 0.35" pos="-0.241 0 0.35" material="wood"/>
      <geom name="carcass_right" type="box" size="0.009 0.25 0.35" pos="0.241 0 0.35" material="wood"/>
      <geom name="carcass_bottom" type="box" size="0.232 0.25 0.009" pos="0 0 0.009" material="wood"/>
      <geom name="carcass_top" type="box" size="0.232 0.25 0.009" pos="0 0 0.691" material="wood"/>
      <geom name="carcass_back" type="box" size="0.232 0.009 0.332" pos="0 0.241 0.35" material="wood"/>
      <geom name="carcass_divider" type="box" size="0.232 0.24 0.009" pos="0 0 0.5" material="wood"/>
      <!-- Door hinged on the left side of the front (x = -0.247), opening outwards (-y). -->
      <body name="door" pos="-0.247 -0.268 0.25">
        <joint name="door_hinge" type="hinge" axis="0 0 -1" range="0 1.7" damping="0.6" frictionloss="0.15"
               armature="0.02"/>
        <geom name="door_panel" type="box" size="0.247 0.009 0.24" pos="0.247 0.009 0" material="wood"/>
        <geom name="door_handle_bar" type="capsule" fromto="0.44 -0.047 -0.08 0.44 -0.047 0.08" size="0.007"
              material="metal"/>
        <geom name="door_handle_post_0" type="box" size="0.004 0.02 0.004" pos="0.44 -0.027 -0.065" material="metal"/>
        <geom name="door_handle_post_1" type="box" size="0.004 0.02 0.004" pos="0.44 -0.027 0.065" material="metal"/>
      </body>
      <!-- Drawer above the door, sliding out along -y (the axis points where it opens). -->
      <body name="drawer" pos="0 -0.259 0.6">
        <joint name="drawer_slide" type="slide" axis="0 -1 0" range="0 0.35" damping="6" frictionloss="1"
               armature="0.1"/>
        <geom name="drawer_front" type="box" size="0.244 0.009 0.095" material="wood"/>
        <geom name="drawer_bottom" type="box" size="0.22 0.2 0.006" pos="0 0.21 -0.07" material="wood"/>
        <geom name="drawer_knob" type="cylinder" fromto="0 -0.009 0 0 -0.04 0" size="0.015" material="metal"/>
      </body>
    </body>
  </worldbody>
  <!-- Contacts between a body welded to the world and its children are not filtered: exclude them. -->
  <contact>
    <exclude body1="cabinet" body2="door"/>
    <exclude body1="cabinet" body2="drawer"/>
    <exclude body1="door" body2="drawer"/>
  </contact>
</mujoco>
