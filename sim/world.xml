<!-- r1det world: the R1 robot plus two rooms that share the same place and are switched by geom group.
     group 0: robot (always drawn); group 1: hand-held room and the human teacher;
     group 2: table-top room and its table; group 5: hidden (unused catalog objects).
     Lights: names starting with "hh_" belong to the hand-held room, "tt_" to the table-top room; the
     simulator switches them with model.light_active. Catalog objects, posters and the teacher are added
     by r1det.sim.world at load time (they need procedural textures). Lengths in metres. -->
<mujoco model="r1det_world">
  <compiler angle="degree" autolimits="true"/>
  <!-- gravity off: the robot is position-controlled and every other body is kinematic (mocap) -->
  <option timestep="0.002" gravity="0 0 0" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <visual>
    <!-- shadows and MSAA off: with Mesa's software renderer they cost 10x in speed (see docs/sim.md) -->
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
    <map znear="0.005" zfar="4"/>
  </visual>

  <include file="r1.xml"/>

  <default>
    <default class="room">
      <geom contype="0" conaffinity="0" type="box"/>
      <default class="hh">
        <geom group="1"/>
      </default>
      <default class="tt">
        <geom group="2"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="hh_floor_tex" type="2d" builtin="checker" rgb1="0.42 0.36 0.30" rgb2="0.36 0.30 0.25" width="64" height="64"/>
    <material name="hh_floor" texture="hh_floor_tex" texrepeat="8 8"/>
    <texture name="hh_rug_tex" type="2d" builtin="checker" rgb1="0.55 0.12 0.12" rgb2="0.40 0.10 0.25" mark="edge" markrgb="0.9 0.8 0.3" width="64" height="64"/>
    <material name="hh_rug" texture="hh_rug_tex" texrepeat="3 2"/>
    <texture name="tt_floor_tex" type="2d" builtin="checker" rgb1="0.80 0.80 0.76" rgb2="0.25 0.27 0.30" width="64" height="64"/>
    <material name="tt_floor" texture="tt_floor_tex" texrepeat="10 10"/>
    <texture name="tt_wall_tex" type="2d" builtin="gradient" rgb1="0.30 0.48 0.42" rgb2="0.20 0.34 0.30" width="64" height="64"/>
    <material name="tt_wall" texture="tt_wall_tex"/>
    <texture name="tt_wood_tex" type="2d" builtin="gradient" rgb1="0.62 0.44 0.26" rgb2="0.50 0.34 0.18" mark="random" random="0.05" markrgb="0.40 0.27 0.14" width="128" height="128"/>
    <material name="tt_wood" texture="tt_wood_tex" texrepeat="2 2" specular="0.2"/>
    <!-- other table surfaces, switched in by the room factor of the table shift (r1det/sim/room.py) -->
    <texture name="tt_dark_wood_tex" type="2d" builtin="gradient" rgb1="0.34 0.22 0.14" rgb2="0.24 0.15 0.09" mark="random" random="0.06" markrgb="0.16 0.10 0.06" width="128" height="128"/>
    <material name="tt_dark_wood" texture="tt_dark_wood_tex" texrepeat="2 2" specular="0.3"/>
    <texture name="tt_laminate_tex" type="2d" builtin="flat" rgb1="0.88 0.88 0.86" mark="random" random="0.03" markrgb="0.78 0.78 0.76" width="128" height="128"/>
    <material name="tt_laminate" texture="tt_laminate_tex" texrepeat="3 3" specular="0.35"/>
    <texture name="tt_cloth_tex" type="2d" builtin="checker" rgb1="0.80 0.16 0.14" rgb2="0.92 0.90 0.86" width="64" height="64"/>
    <material name="tt_cloth" texture="tt_cloth_tex" texrepeat="6 10" specular="0.02"/>
    <texture name="tt_grey_tex" type="2d" builtin="gradient" rgb1="0.46 0.47 0.49" rgb2="0.38 0.39 0.41" mark="random" random="0.04" markrgb="0.30 0.31 0.33" width="128" height="128"/>
    <material name="tt_grey" texture="tt_grey_tex" texrepeat="2 2" specular="0.15"/>
  </asset>

  <worldbody>
    <!-- ================= hand-held room: living room, cool overhead light ================= -->
    <light name="hh_ceiling_a" pos="1.2 0 2.6" dir="0 0 -1" directional="false" diffuse="0.55 0.58 0.62" specular="0.1 0.1 0.1" attenuation="1 0 0" castshadow="false"/>
    <light name="hh_ceiling_b" pos="-0.5 1.0 2.6" dir="0.3 -0.3 -1" directional="false" diffuse="0.35 0.37 0.40" specular="0.05 0.05 0.05" castshadow="false"/>
    <geom name="hh_floor" class="hh" size="4 4 0.01" pos="0 0 -0.01" material="hh_floor"/>
    <geom name="hh_rug" class="hh" size="0.9 1.3 0.004" pos="1.6 0.3 0.004" material="hh_rug"/>
    <geom name="hh_wall_back" class="hh" size="0.05 4 1.4" pos="3.3 0 1.4" rgba="0.78 0.80 0.84 1"/>
    <geom name="hh_wall_left" class="hh" size="4 0.05 1.4" pos="0 2.6 1.4" rgba="0.70 0.74 0.82 1"/>
    <geom name="hh_wall_right" class="hh" size="4 0.05 1.4" pos="0 -2.6 1.4" rgba="0.80 0.76 0.70 1"/>
    <geom name="hh_wall_front" class="hh" size="0.05 4 1.4" pos="-2.0 0 1.4" rgba="0.75 0.75 0.75 1"/>
    <geom name="hh_door" class="hh" size="0.5 0.02 1.0" pos="2.2 2.54 1.0" rgba="0.45 0.30 0.18 1"/>
    <!-- bookshelf behind the teacher with distractor boxes (all >= 2.9 m from the robot) -->
    <geom name="hh_shelf_side_a" class="hh" size="0.18 0.02 0.9" pos="3.05 0.25 0.9" rgba="0.55 0.40 0.25 1"/>
    <geom name="hh_shelf_side_b" class="hh" size="0.18 0.02 0.9" pos="3.05 -1.25 0.9" rgba="0.55 0.40 0.25 1"/>
    <geom name="hh_shelf_0" class="hh" size="0.18 0.76 0.015" pos="3.05 -0.5 0.4" rgba="0.55 0.40 0.25 1"/>
    <geom name="hh_shelf_1" class="hh" size="0.18 0.76 0.015" pos="3.05 -0.5 0.9" rgba="0.55 0.40 0.25 1"/>
    <geom name="hh_shelf_2" class="hh" size="0.18 0.76 0.015" pos="3.05 -0.5 1.4" rgba="0.55 0.40 0.25 1"/>
    <geom name="hh_shelf_top" class="hh" size="0.18 0.76 0.015" pos="3.05 -0.5 1.8" rgba="0.55 0.40 0.25 1"/>
    <geom name="hh_box_0" class="hh" size="0.10 0.12 0.16" pos="3.05 -1.0 0.58" rgba="0.85 0.35 0.20 1"/>
    <geom name="hh_box_1" class="hh" size="0.12 0.08 0.12" pos="3.05 -0.6 0.54" rgba="0.20 0.50 0.80 1"/>
    <geom name="hh_box_2" class="hh" size="0.10 0.25 0.05" pos="3.05 0.0 0.47" rgba="0.90 0.85 0.30 1"/>
    <geom name="hh_box_3" class="hh" size="0.12 0.05 0.18" pos="3.05 -1.05 1.10" rgba="0.30 0.70 0.35 1"/>
    <geom name="hh_box_4" class="hh" size="0.12 0.05 0.16" pos="3.05 -0.9 1.08" rgba="0.75 0.25 0.55 1"/>
    <geom name="hh_box_5" class="hh" size="0.12 0.06 0.14" pos="3.05 -0.75 1.06" rgba="0.20 0.25 0.60 1"/>
    <geom name="hh_box_6" class="hh" size="0.10 0.20 0.10" pos="3.05 -0.2 1.02" rgba="0.95 0.95 0.90 1"/>
    <geom name="hh_box_7" class="hh" size="0.09 0.09 0.09" pos="3.05 -0.7 1.51" rgba="0.60 0.20 0.20 1"/>
    <geom name="hh_ball" class="hh" type="sphere" size="0.1" pos="3.05 -0.1 1.52" rgba="0.95 0.55 0.10 1"/>
    <!-- sofa on the left -->
    <geom name="hh_sofa_seat" class="hh" size="0.45 0.9 0.22" pos="2.4 1.9 0.22" rgba="0.25 0.35 0.55 1"/>
    <geom name="hh_sofa_back" class="hh" size="0.12 0.9 0.4" pos="2.75 1.9 0.5" rgba="0.22 0.31 0.50 1"/>
    <geom name="hh_sofa_arm" class="hh" size="0.45 0.1 0.32" pos="2.4 0.95 0.32" rgba="0.22 0.31 0.50 1"/>
    <geom name="hh_cushion" class="hh" type="ellipsoid" size="0.08 0.2 0.18" pos="2.6 1.5 0.6" rgba="0.90 0.75 0.30 1"/>
    <!-- desk with a monitor on the right -->
    <geom name="hh_desk_top" class="hh" size="0.4 0.7 0.02" pos="2.2 -2.1 0.74" rgba="0.85 0.85 0.82 1"/>
    <geom name="hh_desk_leg_a" class="hh" size="0.02 0.02 0.36" pos="1.85 -1.45 0.36" rgba="0.2 0.2 0.2 1"/>
    <geom name="hh_desk_leg_b" class="hh" size="0.02 0.02 0.36" pos="2.55 -1.45 0.36" rgba="0.2 0.2 0.2 1"/>
    <geom name="hh_monitor" class="hh" size="0.03 0.3 0.18" pos="2.4 -2.1 1.05" rgba="0.08 0.08 0.1 1"/>
    <geom name="hh_monitor_screen" class="hh" size="0.002 0.28 0.16" pos="2.368 -2.1 1.05" rgba="0.2 0.45 0.7 1"/>
    <geom name="hh_chair" class="hh" type="cylinder" size="0.25 0.25" pos="1.7 -1.7 0.25" rgba="0.15 0.15 0.15 1"/>
    <!-- floor lamp and a plant -->
    <geom name="hh_lamp_pole" class="hh" type="cylinder" size="0.015 0.8" pos="3.0 1.0 0.8" rgba="0.3 0.3 0.3 1"/>
    <geom name="hh_lamp_shade" class="hh" type="cylinder" size="0.18 0.14" pos="3.0 1.0 1.65" rgba="0.95 0.92 0.80 1"/>
    <geom name="hh_pot" class="hh" type="cylinder" size="0.16 0.18" pos="2.9 -1.8 0.18" rgba="0.60 0.30 0.20 1"/>
    <geom name="hh_plant_a" class="hh" type="ellipsoid" size="0.25 0.25 0.4" pos="2.9 -1.8 0.75" rgba="0.15 0.45 0.15 1"/>
    <geom name="hh_plant_b" class="hh" type="ellipsoid" size="0.18 0.18 0.3" pos="2.8 -1.65 1.1" rgba="0.20 0.55 0.20 1"/>

    <!-- ================= table-top room: lab corner, warm side light, tiled floor ================= -->
    <light name="tt_window" pos="0.6 -2.0 2.2" dir="0.1 0.8 -0.6" directional="true" diffuse="0.75 0.62 0.42" specular="0.15 0.12 0.08" castshadow="false"/>
    <light name="tt_spot" pos="0.6 0.6 2.0" dir="0 -0.2 -1" directional="false" diffuse="0.35 0.30 0.25" specular="0.05 0.05 0.05" castshadow="false"/>
    <geom name="tt_floor" class="tt" size="4 4 0.01" pos="0 0 -0.01" material="tt_floor"/>
    <geom name="tt_wall_back" class="tt" size="0.05 4 1.4" pos="2.4 0 1.4" material="tt_wall"/>
    <geom name="tt_wall_left" class="tt" size="4 0.05 1.4" pos="0 2.0 1.4" rgba="0.86 0.78 0.62 1"/>
    <geom name="tt_wall_right" class="tt" size="4 0.05 1.4" pos="0 -2.0 1.4" rgba="0.86 0.78 0.62 1"/>
    <geom name="tt_wall_front" class="tt" size="0.05 4 1.4" pos="-2.0 0 1.4" rgba="0.7 0.7 0.7 1"/>
    <geom name="tt_window_pane" class="tt" size="0.6 0.01 0.45" pos="0.8 -1.94 1.5" rgba="0.85 0.92 1.0 1"/>
    <!-- the table: top surface at z = 0.72, spanning x 0.32..1.02, y -0.6..0.6 -->
    <geom name="tt_table_top" class="tt" size="0.35 0.6 0.015" pos="0.67 0 0.705" material="tt_wood"/>
    <geom name="tt_table_leg_a" class="tt" size="0.025 0.025 0.345" pos="0.37 0.55 0.345" rgba="0.3 0.3 0.32 1"/>
    <geom name="tt_table_leg_b" class="tt" size="0.025 0.025 0.345" pos="0.37 -0.55 0.345" rgba="0.3 0.3 0.32 1"/>
    <geom name="tt_table_leg_c" class="tt" size="0.025 0.025 0.345" pos="0.97 0.55 0.345" rgba="0.3 0.3 0.32 1"/>
    <geom name="tt_table_leg_d" class="tt" size="0.025 0.025 0.345" pos="0.97 -0.55 0.345" rgba="0.3 0.3 0.32 1"/>
    <!-- cabinet and boxes behind the table -->
    <geom name="tt_cabinet" class="tt" size="0.22 0.5 0.5" pos="2.1 0.9 0.5" rgba="0.85 0.86 0.88 1"/>
    <geom name="tt_cabinet_door" class="tt" size="0.005 0.23 0.45" pos="1.875 1.15 0.5" rgba="0.70 0.72 0.75 1"/>
    <geom name="tt_crate_a" class="tt" size="0.2 0.25 0.15" pos="2.0 -0.6 0.15" rgba="0.55 0.45 0.30 1"/>
    <geom name="tt_crate_b" class="tt" size="0.15 0.15 0.12" pos="2.0 -0.55 0.42" rgba="0.25 0.40 0.65 1"/>
    <geom name="tt_bin" class="tt" type="cylinder" size="0.16 0.25" pos="1.5 1.4 0.25" rgba="0.15 0.50 0.30 1"/>
  </worldbody>
</mujoco>
