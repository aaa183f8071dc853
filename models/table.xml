<!--
  The fire table of the embodied experiment (paper section 7.2.2, Fig. 12): five cups A-E in a row,
  three lights under each cup (a fire's intensity, 0-3 lit), and one spring-loaded push button per
  fire for each teammate: button_robot_* on the robot's side (-x), button_human_* on the human's
  side (+x). Derivation and conventions: models/README.md.

  Frame: the scene origin is the floor under the arm's base; the table is in front of it along +x.
    table top z = 0.75, top spans x 0.25 .. 0.85, y -0.69 .. 0.51
    cups A..E at x = 0.55, y = -0.45, -0.27, -0.09, 0.09, 0.27
    robot buttons at x = 0.43, human buttons at x = 0.67, same y as their cup
    button cap top at rest z = 0.788, travel 10 mm (slide joint range -0.010 .. 0)

  Lights: geoms light_<cup>_<k>, k = 1..3, material light_off. Switch them at runtime either by
  model.geom_matid[g] = id of material light_on (emissive) or light_off, or by writing
  model.geom_rgba[g] (a geom rgba other than the default overrides its material's colour).

  Contact bits: static scenery contype=1 conaffinity=1; button caps contype=4 conaffinity=2, so a
  cap touches only the arm (contype=2 conaffinity=1) or a hand with the arm's bits, never its own
  housing or the table.
-->
<mujoco model="fire_table">
  <compiler angle="radian" autolimits="true"/>

  <visual>
    <quality shadowsize="1024"/>
  </visual>

  <default>
    <default class="table">
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.02 0.001"/>
      <default class="table_visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="table_collision">
        <geom group="3"/>
      </default>
      <default class="light">
        <geom type="cylinder" size="0.0125 0.004" contype="0" conaffinity="0" group="2"
          material="light_off"/>
      </default>
      <default class="button">
        <!-- spring preload: springref 5 mm above the upper stop, k = 200 N/m: 1 N at rest,
             3 N fully pressed. Stiff limit so the preloaded cap does not sink past its stop. -->
        <joint type="slide" axis="0 0 1" range="-0.010 0" stiffness="200" springref="0.005"
          damping="2" armature="0.01" solreflimit="0.004 1" solimplimit="0.99 0.999 0.001"/>
        <site type="cylinder" size="0.021 0.004" pos="0 0 0.018" group="4" rgba="0 1 0 0.3"/>
        <default class="button_housing">
          <geom type="cylinder" size="0.028 0.01" pos="0 0 0.01" material="button_housing"
            contype="0" conaffinity="0" group="2"/>
        </default>
        <default class="button_housing_collision">
          <geom type="cylinder" size="0.028 0.01" pos="0 0 0.01" group="3"/>
        </default>
        <!-- the cap is one geom that is both seen and touched (group 2, contact bits 4/2) -->
        <default class="button_cap">
          <geom type="cylinder" size="0.02 0.008" pos="0 0 0.01" contype="4" conaffinity="2"
            condim="3" friction="1 0.02 0.001" solref="0.004 1" solimp="0.95 0.99 0.001"
            group="2" density="0"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="table_wood" rgba="0.62 0.47 0.32 1" specular="0.2" shininess="0.2"/>
    <material name="table_leg" rgba="0.3 0.3 0.32 1" specular="0.3" shininess="0.3"/>
    <material name="cup" rgba="0.9 0.93 0.95 0.22" specular="0.3" shininess="0.6"/>
    <material name="cup_charred" rgba="0.12 0.1 0.09 0.85" specular="0.1" shininess="0.1"/>
    <material name="light_off" rgba="0.2 0.18 0.16 1" emission="0.5" specular="0.2"
      shininess="0.3"/>
    <material name="light_on" rgba="1 0.35 0.05 1" emission="1" specular="0.5" shininess="0.5"/>
    <material name="button_housing" rgba="0.15 0.15 0.16 1" specular="0.3" shininess="0.3"/>
    <material name="button_robot" rgba="0.85 0.12 0.1 1" specular="0.4" shininess="0.5"/>
    <material name="button_human" rgba="0.1 0.35 0.85 1" specular="0.4" shininess="0.5"/>
    <material name="label_robot" rgba="0.85 0.12 0.1 1"/>
    <material name="label_human" rgba="0.1 0.35 0.85 1"/>
  </asset>

  <worldbody>
    <light name="table_key" mode="fixed" pos="0.35 -0.89 2.6" dir="0.1 0.35 -1"
      directional="false" castshadow="true" diffuse="0.65 0.65 0.65" specular="0.2 0.2 0.2"
      cutoff="60" exponent="2"/>
    <camera name="overview" mode="fixed" pos="1.7 -0.45 1.75"
      xyaxes="0.2541 0.9672 0 -0.4845 0.1273 0.8654" fovy="45"/>

    <body name="table" childclass="table" pos="0.55 -0.09 0">
      <geom name="table_top_visual" class="table_visual" type="box" size="0.3 0.6 0.015"
        pos="0 0 0.735" material="table_wood"/>
      <geom name="table_top" class="table_collision" type="box" size="0.3 0.6 0.015"
        pos="0 0 0.735"/>
      <geom name="table_leg_1_visual" class="table_visual" type="box" size="0.025 0.025 0.36"
        pos="0.26 0.56 0.36" material="table_leg"/>
      <geom name="table_leg_1" class="table_collision" type="box" size="0.025 0.025 0.36"
        pos="0.26 0.56 0.36"/>
      <geom name="table_leg_2_visual" class="table_visual" type="box" size="0.025 0.025 0.36"
        pos="0.26 -0.56 0.36" material="table_leg"/>
      <geom name="table_leg_2" class="table_collision" type="box" size="0.025 0.025 0.36"
        pos="0.26 -0.56 0.36"/>
      <geom name="table_leg_3_visual" class="table_visual" type="box" size="0.025 0.025 0.36"
        pos="-0.26 0.56 0.36" material="table_leg"/>
      <geom name="table_leg_3" class="table_collision" type="box" size="0.025 0.025 0.36"
        pos="-0.26 0.56 0.36"/>
      <geom name="table_leg_4_visual" class="table_visual" type="box" size="0.025 0.025 0.36"
        pos="-0.26 -0.56 0.36" material="table_leg"/>
      <geom name="table_leg_4" class="table_collision" type="box" size="0.025 0.025 0.36"
        pos="-0.26 -0.56 0.36"/>
      <!-- robot-side and human-side edge strips (colour key of the buttons) -->
      <geom name="edge_robot" class="table_visual" type="box" size="0.005 0.6 0.016"
        pos="-0.302 0 0.735" material="label_robot"/>
      <geom name="edge_human" class="table_visual" type="box" size="0.005 0.6 0.016"
        pos="0.302 0 0.735" material="label_human"/>
    </body>

    <!-- fire A -->
    <body name="fire_A" childclass="table" pos="0.55 -0.45 0.75">
      <geom name="cup_A" class="table_visual" type="cylinder" size="0.042 0.05" pos="0 0 0.05"
        material="cup"/>
      <geom name="cup_A_collision" class="table_collision" type="cylinder" size="0.042 0.05"
        pos="0 0 0.05"/>
      <geom name="light_A_1" class="light" pos="0 -0.026 0.004"/>
      <geom name="light_A_2" class="light" pos="0 0 0.004"/>
      <geom name="light_A_3" class="light" pos="0 0.026 0.004"/>
    </body>
    <!-- fire B -->
    <body name="fire_B" childclass="table" pos="0.55 -0.27 0.75">
      <geom name="cup_B" class="table_visual" type="cylinder" size="0.042 0.05" pos="0 0 0.05"
        material="cup"/>
      <geom name="cup_B_collision" class="table_collision" type="cylinder" size="0.042 0.05"
        pos="0 0 0.05"/>
      <geom name="light_B_1" class="light" pos="0 -0.026 0.004"/>
      <geom name="light_B_2" class="light" pos="0 0 0.004"/>
      <geom name="light_B_3" class="light" pos="0 0.026 0.004"/>
    </body>
    <!-- fire C -->
    <body name="fire_C" childclass="table" pos="0.55 -0.09 0.75">
      <geom name="cup_C" class="table_visual" type="cylinder" size="0.042 0.05" pos="0 0 0.05"
        material="cup"/>
      <geom name="cup_C_collision" class="table_collision" type="cylinder" size="0.042 0.05"
        pos="0 0 0.05"/>
      <geom name="light_C_1" class="light" pos="0 -0.026 0.004"/>
      <geom name="light_C_2" class="light" pos="0 0 0.004"/>
      <geom name="light_C_3" class="light" pos="0 0.026 0.004"/>
    </body>
    <!-- fire D -->
    <body name="fire_D" childclass="table" pos="0.55 0.09 0.75">
      <geom name="cup_D" class="table_visual" type="cylinder" size="0.042 0.05" pos="0 0 0.05"
        material="cup"/>
      <geom name="cup_D_collision" class="table_collision" type="cylinder" size="0.042 0.05"
        pos="0 0 0.05"/>
      <geom name="light_D_1" class="light" pos="0 -0.026 0.004"/>
      <geom name="light_D_2" class="light" pos="0 0 0.004"/>
      <geom name="light_D_3" class="light" pos="0 0.026 0.004"/>
    </body>
    <!-- fire E -->
    <body name="fire_E" childclass="table" pos="0.55 0.27 0.75">
      <geom name="cup_E" class="table_visual" type="cylinder" size="0.042 0.05" pos="0 0 0.05"
        material="cup"/>
      <geom name="cup_E_collision" class="table_collision" type="cylinder" size="0.042 0.05"
        pos="0 0 0.05"/>
      <geom name="light_E_1" class="light" pos="0 -0.026 0.004"/>
      <geom name="light_E_2" class="light" pos="0 0 0.004"/>
      <geom name="light_E_3" class="light" pos="0 0.026 0.004"/>
    </body>
    <body name="button_robot_A_mount" childclass="button" pos="0.43 -0.45 0.75">
      <geom name="button_robot_A_housing" class="button_housing"/>
      <geom name="button_robot_A_housing_collision" class="button_housing_collision"/>
      <body name="button_robot_A" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_robot_A_joint"/>
        <geom name="button_robot_A_cap" class="button_cap" material="button_robot"/>
        <site name="button_robot_A_site"/>
      </body>
    </body>
    <body name="button_robot_B_mount" childclass="button" pos="0.43 -0.27 0.75">
      <geom name="button_robot_B_housing" class="button_housing"/>
      <geom name="button_robot_B_housing_collision" class="button_housing_collision"/>
      <body name="button_robot_B" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_robot_B_joint"/>
        <geom name="button_robot_B_cap" class="button_cap" material="button_robot"/>
        <site name="button_robot_B_site"/>
      </body>
    </body>
    <body name="button_robot_C_mount" childclass="button" pos="0.43 -0.09 0.75">
      <geom name="button_robot_C_housing" class="button_housing"/>
      <geom name="button_robot_C_housing_collision" class="button_housing_collision"/>
      <body name="button_robot_C" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_robot_C_joint"/>
        <geom name="button_robot_C_cap" class="button_cap" material="button_robot"/>
        <site name="button_robot_C_site"/>
      </body>
    </body>
    <body name="button_robot_D_mount" childclass="button" pos="0.43 0.09 0.75">
      <geom name="button_robot_D_housing" class="button_housing"/>
      <geom name="button_robot_D_housing_collision" class="button_housing_collision"/>
      <body name="button_robot_D" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_robot_D_joint"/>
        <geom name="button_robot_D_cap" class="button_cap" material="button_robot"/>
        <site name="button_robot_D_site"/>
      </body>
    </body>
    <body name="button_robot_E_mount" childclass="button" pos="0.43 0.27 0.75">
      <geom name="button_robot_E_housing" class="button_housing"/>
      <geom name="button_robot_E_housing_collision" class="button_housing_collision"/>
      <body name="button_robot_E" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_robot_E_joint"/>
        <geom name="button_robot_E_cap" class="button_cap" material="button_robot"/>
        <site name="button_robot_E_site"/>
      </body>
    </body>
    <body name="button_human_A_mount" childclass="button" pos="0.67 -0.45 0.75">
      <geom name="button_human_A_housing" class="button_housing"/>
      <geom name="button_human_A_housing_collision" class="button_housing_collision"/>
      <body name="button_human_A" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_human_A_joint"/>
        <geom name="button_human_A_cap" class="button_cap" material="button_human"/>
        <site name="button_human_A_site"/>
      </body>
    </body>
    <body name="button_human_B_mount" childclass="button" pos="0.67 -0.27 0.75">
      <geom name="button_human_B_housing" class="button_housing"/>
      <geom name="button_human_B_housing_collision" class="button_housing_collision"/>
      <body name="button_human_B" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_human_B_joint"/>
        <geom name="button_human_B_cap" class="button_cap" material="button_human"/>
        <site name="button_human_B_site"/>
      </body>
    </body>
    <body name="button_human_C_mount" childclass="button" pos="0.67 -0.09 0.75">
      <geom name="button_human_C_housing" class="button_housing"/>
      <geom name="button_human_C_housing_collision" class="button_housing_collision"/>
      <body name="button_human_C" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_human_C_joint"/>
        <geom name="button_human_C_cap" class="button_cap" material="button_human"/>
        <site name="button_human_C_site"/>
      </body>
    </body>
    <body name="button_human_D_mount" childclass="button" pos="0.67 0.09 0.75">
      <geom name="button_human_D_housing" class="button_housing"/>
      <geom name="button_human_D_housing_collision" class="button_housing_collision"/>
      <body name="button_human_D" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_human_D_joint"/>
        <geom name="button_human_D_cap" class="button_cap" material="button_human"/>
        <site name="button_human_D_site"/>
      </body>
    </body>
    <body name="button_human_E_mount" childclass="button" pos="0.67 0.27 0.75">
      <geom name="button_human_E_housing" class="button_housing"/>
      <geom name="button_human_E_housing_collision" class="button_housing_collision"/>
      <body name="button_human_E" pos="0 0 0.02">
        <inertial pos="0 0 0.01" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="button_human_E_joint"/>
        <geom name="button_human_E_cap" class="button_cap" material="button_human"/>
        <site name="button_human_E_site"/>
      </body>
    </body>
  </worldbody>

  <sensor>
    <touch name="button_robot_A_touch" site="button_robot_A_site"/>
    <touch name="button_robot_B_touch" site="button_robot_B_site"/>
    <touch name="button_robot_C_touch" site="button_robot_C_site"/>
    <touch name="button_robot_D_touch" site="button_robot_D_site"/>
    <touch name="button_robot_E_touch" site="button_robot_E_site"/>
    <touch name="button_human_A_touch" site="button_human_A_site"/>
    <touch name="button_human_B_touch" site="button_human_B_site"/>
    <touch name="button_human_C_touch" site="button_human_C_site"/>
    <touch name="button_human_D_touch" site="button_human_D_site"/>
    <touch name="button_human_E_touch" site="button_human_E_site"/>
  </sensor>
</mujoco>
