<!--
  The embodied fire scene: the PR2-like right arm (pr2_arm.xml, base at the origin, facing +x) at
  the fire table (table.xml, cup line at x = 0.50), a floor, a skybox and fill lights.

  The two files are included, so their names stay unprefixed (shoulder_pan, button_robot_A, ...);
  their default classes are prefixed by file (pr2*, table*, light, button*) so they do not clash.

  Keyframe "home": the one from pr2_arm.xml. MuJoCo pads a keyframe that is shorter than the
  model with qpos0, so in this scene it is the arm's home configuration with every button at 0
  (its rest position against the upper stop). A second key named "home" here would be rejected as
  a repeated name, which is why the scene does not declare its own.

  The only shadow-casting light is table_key in table.xml (offscreen rendering speed on the CPU).
-->
<mujoco model="fire_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <include file="pr2_arm.xml"/>
  <include file="table.xml"/>

  <statistic center="0.35 0 0.85" extent="1.2"/>

  <visual>
    <headlight diffuse="0.35 0.35 0.35" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="150" elevation="-25" offwidth="1280" offheight="960"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0"
      width="512" height="3072"/>
    <texture name="floor" type="2d" builtin="checker" mark="edge" rgb1="0.25 0.27 0.3"
      rgb2="0.18 0.2 0.22" markrgb="0.5 0.5 0.5" width="300" height="300"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="5 5" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="fill" pos="0 0 3" dir="0 0 -1" directional="true" castshadow="false"
      diffuse="0.35 0.35 0.35" specular="0.1 0.1 0.1"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="1" conaffinity="1"/>
  </worldbody>
</mujoco>
