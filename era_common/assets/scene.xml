<!-- The servicing scene: the ERA arm on the servicing satellite, the client satellite and its MLI blanket.
     World frame: arm base (D-H frame 0) at the origin, z up, the client satellite along -X.
     Numbers and their sources: assets/README.md. -->
<mujoco model="era_servicing_scene">
  <include file="era_arm.xml"/>
  <!-- The tool box on the servicing satellite and the tools, each held on the flange or in its slot by a weld. -->
  <include file="era_tools.xml"/>

  <compiler angle="radian" autolimits="true"/>
  <!-- Low gravity as in the seed's Gazebo world (seed section 2.4); 2 ms step. -->
  <option timestep="0.002" gravity="0 0 -2.5"/>

  <statistic center="-1.8 0 1.2" extent="6"/>

  <!-- Black space: no skybox. Without one MuJoCo clears every picture to black (0, 0, 0) and draws no
       sky; fog is off, so haze plays no part. The gradient skybox this replaced (0.02 0.02 0.05 above,
       black below) looked the same and cost camera render time on a software GL: assets/README.md. -->
  <visual>
    <headlight diffuse="0.35 0.35 0.35" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <quality shadowsize="0"/>
    <global offwidth="1280" offheight="960" azimuth="150" elevation="-20"/>
    <map znear="0.01" zfar="50"/>
  </visual>

  <default>
    <default class="spacecraft">
      <!-- Satellite geoms collide with the arms (contype 1 of the first arm's collision class, 2 of a second arm's:
           era_common/arm_mount.py), not with each other. -->
      <geom contype="0" conaffinity="3" group="1" density="0"/>
    </default>
    <!-- The client's docking latch (assets/README.md, "The client satellite"): N/m and N·s/m, N·m/rad and
         N·m·s/rad, every joint at the latch point (client frame). -->
    <default class="dock_slide">
      <joint type="slide" pos="0.8 0 -0.75" stiffness="1e6" damping="1871" limited="false" armature="0"/>
    </default>
    <default class="dock_hinge">
      <joint type="hinge" pos="0.8 0 -0.75" stiffness="5e4" damping="524" limited="false" armature="0"/>
    </default>
    <default class="flap">
      <geom type="box" contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>

  <asset>
    <material name="bus" rgba="0.72 0.72 0.74 1" specular="0.3"/>
    <material name="bus_dark" rgba="0.35 0.36 0.4 1"/>
    <material name="solar" rgba="0.08 0.12 0.35 1" specular="0.6"/>
    <material name="mli" rgba="0.86 0.68 0.22 1" specular="0.7" shininess="0.6"/>
    <material name="hull" rgba="0.55 0.5 0.45 1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="2 -3 6" dir="-0.3 0.4 -1" directional="true" diffuse="0.9 0.9 0.85" castshadow="false"/>

    <!-- Servicing satellite: the arm base sits on the centre of its top face (world origin). -->
    <body name="servicer" childclass="spacecraft">
      <geom name="servicer_bus" type="box" size="0.7 0.7 0.7" pos="0 0 -0.72" material="bus"/>
      <geom name="servicer_adapter" type="cylinder" size="0.25 0.01" pos="0 0 -0.01" material="bus_dark"/>
      <geom name="servicer_panel_left" type="box" size="0.6 1.6 0.01" pos="0.2 2.4 -0.72" material="solar"/>
      <geom name="servicer_panel_right" type="box" size="0.6 1.6 0.01" pos="0.2 -2.4 -0.72" material="solar"/>
      <geom name="servicer_boom_left" type="cylinder" size="0.03 0.05" pos="0.2 0.75 -0.72" zaxis="0 1 0" material="bus_dark"/>
      <geom name="servicer_boom_right" type="cylinder" size="0.03 0.05" pos="0.2 -0.75 -0.72" zaxis="0 1 0" material="bus_dark"/>
      <geom name="servicer_dish" type="cylinder" size="0.35 0.02" pos="0.72 0 -0.5" zaxis="1 0 0" material="bus_dark"/>
    </body>

    <!-- The servicer's docking probe: from its -X face to the client's latch (client_dock). Drawn only: it
         neither collides nor has mass (the servicer is the world). -->
    <body name="docking_probe">
      <geom name="docking_probe" type="capsule" size="0.04" fromto="-0.7 0 -0.5 -3.506 0 0.25"
            contype="0" conaffinity="0" group="1" density="0" material="bus_dark"/>
    </body>

    <!-- Client satellite: its +X hull face at x = -3.506 m, facing the arm. A small satellite of 350 kg held to
         the servicer by its docking latch (client_dock, on the servicer's docking probe), a stiff 6-DOF
         spring-damper: three slides and three hinges at the latch, each with its stiffness and damping, their
         springref the latch's preload that carries the client's weight in the scene's gravity (at rest, every
         dock joint at 0 is an equilibrium). Mass, inertia, stiffness, damping and their sources:
         assets/README.md, "The client satellite". -->
    <body name="client" childclass="spacecraft" pos="-4.306 0 1.0">
      <inertial pos="-0.0114286 0 0" mass="350" diaginertia="313.251 161.922 296.971"/>
      <joint name="client_dock_x" class="dock_slide" axis="1 0 0" springref="0"/>
      <joint name="client_dock_y" class="dock_slide" axis="0 1 0" springref="0"/>
      <joint name="client_dock_z" class="dock_slide" axis="0 0 1" springref="0.000875"/>
      <joint name="client_dock_rx" class="dock_hinge" axis="1 0 0" springref="0"/>
      <joint name="client_dock_ry" class="dock_hinge" axis="0 1 0" springref="0.0142000005"/>
      <joint name="client_dock_rz" class="dock_hinge" axis="0 0 1" springref="0"/>
      <site name="client_dock" pos="0.8 0 -0.75" size="0.03" group="5"/>
      <geom name="client_bus" type="box" size="0.8 0.9 0.9" material="hull"/>
      <geom name="client_panel_left" type="box" size="0.5 1.5 0.01" pos="-0.2 2.45 0" material="solar"/>
      <geom name="client_panel_right" type="box" size="0.5 1.5 0.01" pos="-0.2 -2.45 0" material="solar"/>
      <geom name="client_nozzle" type="cylinder" size="0.2 0.15" pos="-0.95 0 0" zaxis="1 0 0" material="bus_dark"/>
      <!-- MLI blanket: 1.0 m (along world y) x 0.6 m (along world z) x 6 mm on the +X face.
           Its mid-plane is at x = -3.503 m; its outer surface at x = -3.500 m. -->
      <body name="blanket" pos="0.803 0 0">
        <site name="blanket_center" size="0.01" zaxis="1 0 0"/>
        <geom name="blanket" type="box" size="0.003 0.5 0.3" material="mli"/>
      </body>
    </body>
    <!-- Flap slots (era_common/flap_slots.py): four flaps the blanket's cuts may free, each a body on a
         hinge with a thin box, and a dark "opening" patch on the blanket's face where the flap was. Until
         a flap forms a slot is a 0.2 mm speck inside the blanket; at formation the sim (and every renderer
         of the scene) sets its hinge's pose and its boxes' sizes through the model's fields. Visual only
         (no contacts); a joint equality ("lock") holds each hinge at its angle, a connect ("grasp") pins the blanket tool's
         tip to the free edge. -->
    <body name="flap0">
      <joint name="flap0_hinge" type="hinge" axis="1 0 0" limited="false" damping="0.01"/>
      <inertial pos="0 0.1 0" mass="0.045" diaginertia="8.4e-5 3.4e-4 4.2e-4"/>
      <geom name="flap0" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.86 0.68 0.22 1"/>
      <site name="flap0_edge" pos="-3.503 0 1" size="0.004" group="5"/>
    </body>
    <geom name="flap0_opening" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.16 0.15 0.14 1"/>
    <body name="flap1">
      <joint name="flap1_hinge" type="hinge" axis="1 0 0" limited="false" damping="0.01"/>
      <inertial pos="0 0.1 0" mass="0.045" diaginertia="8.4e-5 3.4e-4 4.2e-4"/>
      <geom name="flap1" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.86 0.68 0.22 1"/>
      <site name="flap1_edge" pos="-3.503 0 1" size="0.004" group="5"/>
    </body>
    <geom name="flap1_opening" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.16 0.15 0.14 1"/>
    <body name="flap2">
      <joint name="flap2_hinge" type="hinge" axis="1 0 0" limited="false" damping="0.01"/>
      <inertial pos="0 0.1 0" mass="0.045" diaginertia="8.4e-5 3.4e-4 4.2e-4"/>
      <geom name="flap2" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.86 0.68 0.22 1"/>
      <site name="flap2_edge" pos="-3.503 0 1" size="0.004" group="5"/>
    </body>
    <geom name="flap2_opening" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.16 0.15 0.14 1"/>
    <body name="flap3">
      <joint name="flap3_hinge" type="hinge" axis="1 0 0" limited="false" damping="0.01"/>
      <inertial pos="0 0.1 0" mass="0.045" diaginertia="8.4e-5 3.4e-4 4.2e-4"/>
      <geom name="flap3" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.86 0.68 0.22 1"/>
      <site name="flap3_edge" pos="-3.503 0 1" size="0.004" group="5"/>
    </body>
    <geom name="flap3_opening" class="flap" size="0.0001 0.0001 0.0001" pos="-3.503 0 1" rgba="0.16 0.15 0.14 1"/>
  </worldbody>

  <!-- The flaps' hinges held at their angle (polycoef[0], set at run time), and the blanket tool's grasp. -->
  <equality>
    <joint name="flap0_lock" joint1="flap0_hinge" polycoef="0 0 0 0 0"/>
    <connect name="flap0_grasp" site1="gripper_tip" site2="flap0_edge" active="false" solref="0.02 1"/>
    <joint name="flap1_lock" joint1="flap1_hinge" polycoef="0 0 0 0 0"/>
    <connect name="flap1_grasp" site1="gripper_tip" site2="flap1_edge" active="false" solref="0.02 1"/>
    <joint name="flap2_lock" joint1="flap2_hinge" polycoef="0 0 0 0 0"/>
    <connect name="flap2_grasp" site1="gripper_tip" site2="flap2_edge" active="false" solref="0.02 1"/>
    <joint name="flap3_lock" joint1="flap3_hinge" polycoef="0 0 0 0 0"/>
    <connect name="flap3_grasp" site1="gripper_tip" site2="flap3_edge" active="false" solref="0.02 1"/>
  </equality>

  <!-- The cut model is geometric: the blade passes through the blanket without contact forces. -->
  <contact>
    <exclude body1="cutter" body2="blanket"/>
  </contact>
</mujoco>
