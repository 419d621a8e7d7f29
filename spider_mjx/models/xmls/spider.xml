<!--
  Experiment II of Alshurafa & Harmon (2006): a rigid-body spider for MuJoCo and MJX.

  A small legged robot of about 1 kg and 40 cm leg span (sizes and masses are ours; the paper
  gives none). Cephalothorax: solid sphere, radius 5 cm, 0.5 kg. Eight legs on its equator at
  40 degree intervals (+-20, +-60, +-100, +-140 degrees from the forward axis +x, L = left, R =
  right, 1..4 front to back). Each leg is three solid capsules of radius 8 mm and uniform density,
  femur 8 cm rising 30 degrees, tibia 10 cm falling 60 degrees, tarsus 6 cm falling 80 degrees,
  0.02 kg each; the knee and ankle are fixed (the capsules share one body). The hip is a
  universal joint: yaw about the body's vertical, then pitch about the leg's horizontal tangent
  (MuJoCo chains joints of one body, so the two axes stay perpendicular), each limited to
  +-30 degrees. One velocity motor per hip axis (16), as ODE's joint motors: the commanded
  angular velocity (within +-pi rad/s) moves the motor's set point, held within the joint's
  +-30 degrees (actrange is in radians: MuJoCo converts no actuator range from degrees), and a
  servo (5 N m/rad, joint damping 0.05 N m s/rad) drives the joint after it with torque capped
  at 0.6 N m.

  Solver settings, chosen against MuJoCo C (docs/performance.md): MJX and C agree to ~1e-4 in qpos over
  3.5 s only with the Euler integrator and elliptic friction cones. With implicitfast they part
  within one step once a motor's torque saturates in the air, and with pyramidal cones within a
  few steps of a foot touching down. The motor armature (2e-3 kg m^2, a geared motor's rotor)
  keeps the explicit servo stable at 5 ms. Newton with 4 iterations and 8 line-search steps.
-->
<mujoco model="spider">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.005" integrator="Euler" cone="elliptic" solver="Newton" iterations="4" ls_iterations="8"/>

  <default>
    <geom contype="0" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"/>
    <default class="hip">
      <joint type="hinge" range="-30 30" damping="0.05" armature="0.002"/>
    </default>
    <default class="limb">
      <geom type="capsule" size="0.008" mass="0.02" rgba="0.45 0.3 0.2 1"/>
    </default>
    <!-- Only the tarsi and the body touch the floor: legs never meet each other in the gaits
         this model is for, and fewer collision pairs keep MJX fast. -->
    <default class="foot">
      <geom type="capsule" size="0.008" mass="0.02" conaffinity="1" rgba="0.3 0.2 0.15 1"/>
    </default>
    <!-- A velocity motor as ODE's: the commanded angular velocity moves a set point (the
         actuator's activation) at that rate within the joint's range, and a stiff servo drives
         the joint after it with its torque capped; a zero command holds the joint still. -->
    <default class="motor">
      <intvelocity kp="5" ctrlrange="-3.14159 3.14159" actrange="-0.5235988 0.5235988" forcerange="-0.6 0.6"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="0" rgba="0.8 0.85 0.9 1"/>
    <body name="cephalothorax" pos="0 0 0.11469">
      <freejoint name="root"/>
      <geom name="cephalothorax" type="sphere" size="0.05" mass="0.5" conaffinity="1" rgba="0.35 0.25 0.2 1"/>
      <site name="body_center" size="0.005"/>
      <body name="L1_leg" pos="0.046984631 0.017101007 0" euler="0 0 20">
        <joint name="L1_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="L1_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="L1_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="L1_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="L1_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="L1_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
      <body name="L2_leg" pos="0.025000000 0.043301270 0" euler="0 0 60">
        <joint name="L2_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="L2_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="L2_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="L2_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="L2_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="L2_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
      <body name="L3_leg" pos="-0.008682409 0.049240388 0" euler="0 0 100">
        <joint name="L3_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="L3_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="L3_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="L3_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="L3_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="L3_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
      <body name="L4_leg" pos="-0.038302222 0.032139380 0" euler="0 0 140">
        <joint name="L4_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="L4_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="L4_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="L4_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="L4_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="L4_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
      <body name="R1_leg" pos="0.046984631 -0.017101007 0" euler="0 0 -20">
        <joint name="R1_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="R1_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="R1_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="R1_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="R1_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="R1_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
      <body name="R2_leg" pos="0.025000000 -0.043301270 0" euler="0 0 -60">
        <joint name="R2_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="R2_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="R2_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="R2_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="R2_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="R2_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
      <body name="R3_leg" pos="-0.008682409 -0.049240388 0" euler="0 0 -100">
        <joint name="R3_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="R3_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="R3_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="R3_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="R3_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="R3_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
      <body name="R4_leg" pos="-0.038302222 -0.032139380 0" euler="0 0 -140">
        <joint name="R4_hip_yaw" class="hip" axis="0 0 1"/>
        <joint name="R4_hip_pitch" class="hip" axis="0 -1 0"/>
        <geom name="R4_femur" class="limb" fromto="0.00000 0 0.00000 0.06928 0 0.04000"/>
        <geom name="R4_tibia" class="limb" fromto="0.06928 0 0.04000 0.11928 0 -0.04660"/>
        <geom name="R4_tarsus" class="foot" fromto="0.11928 0 -0.04660 0.12970 0 -0.10569"/>
        <site name="R4_foot" pos="0.12970 0 -0.10569" size="0.0080"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <intvelocity name="L1_yaw" joint="L1_hip_yaw" class="motor"/>
    <intvelocity name="L1_pitch" joint="L1_hip_pitch" class="motor"/>
    <intvelocity name="L2_yaw" joint="L2_hip_yaw" class="motor"/>
    <intvelocity name="L2_pitch" joint="L2_hip_pitch" class="motor"/>
    <intvelocity name="L3_yaw" joint="L3_hip_yaw" class="motor"/>
    <intvelocity name="L3_pitch" joint="L3_hip_pitch" class="motor"/>
    <intvelocity name="L4_yaw" joint="L4_hip_yaw" class="motor"/>
    <intvelocity name="L4_pitch" joint="L4_hip_pitch" class="motor"/>
    <intvelocity name="R1_yaw" joint="R1_hip_yaw" class="motor"/>
    <intvelocity name="R1_pitch" joint="R1_hip_pitch" class="motor"/>
    <intvelocity name="R2_yaw" joint="R2_hip_yaw" class="motor"/>
    <intvelocity name="R2_pitch" joint="R2_hip_pitch" class="motor"/>
    <intvelocity name="R3_yaw" joint="R3_hip_yaw" class="motor"/>
    <intvelocity name="R3_pitch" joint="R3_hip_pitch" class="motor"/>
    <intvelocity name="R4_yaw" joint="R4_hip_yaw" class="motor"/>
    <intvelocity name="R4_pitch" joint="R4_hip_pitch" class="motor"/>
  </actuator>

  <sensor>
    <framepos name="body_pos" objtype="body" objname="cephalothorax"/>
    <framequat name="body_quat" objtype="body" objname="cephalothorax"/>
    <framepos name="L1_foot_pos" objtype="site" objname="L1_foot"/>
    <framepos name="L2_foot_pos" objtype="site" objname="L2_foot"/>
    <framepos name="L3_foot_pos" objtype="site" objname="L3_foot"/>
    <framepos name="L4_foot_pos" objtype="site" objname="L4_foot"/>
    <framepos name="R1_foot_pos" objtype="site" objname="R1_foot"/>
    <framepos name="R2_foot_pos" objtype="site" objname="R2_foot"/>
    <framepos name="R3_foot_pos" objtype="site" objname="R3_foot"/>
    <framepos name="R4_foot_pos" objtype="site" objname="R4_foot"/>
    <actuatorfrc name="L1_yaw_torque" actuator="L1_yaw"/>
    <actuatorfrc name="L1_pitch_torque" actuator="L1_pitch"/>
    <actuatorfrc name="L2_yaw_torque" actuator="L2_yaw"/>
    <actuatorfrc name="L2_pitch_torque" actuator="L2_pitch"/>
    <actuatorfrc name="L3_yaw_torque" actuator="L3_yaw"/>
    <actuatorfrc name="L3_pitch_torque" actuator="L3_pitch"/>
    <actuatorfrc name="L4_yaw_torque" actuator="L4_yaw"/>
    <actuatorfrc name="L4_pitch_torque" actuator="L4_pitch"/>
    <actuatorfrc name="R1_yaw_torque" actuator="R1_yaw"/>
    <actuatorfrc name="R1_pitch_torque" actuator="R1_pitch"/>
    <actuatorfrc name="R2_yaw_torque" actuator="R2_yaw"/>
    <actuatorfrc name="R2_pitch_torque" actuator="R2_pitch"/>
    <actuatorfrc name="R3_yaw_torque" actuator="R3_yaw"/>
    <actuatorfrc name="R3_pitch_torque" actuator="R3_pitch"/>
    <actuatorfrc name="R4_yaw_torque" actuator="R4_yaw"/>
    <actuatorfrc name="R4_pitch_torque" actuator="R4_pitch"/>
    <jointvel name="L1_yaw_rate" joint="L1_hip_yaw"/>
    <jointvel name="L1_pitch_rate" joint="L1_hip_pitch"/>
    <jointvel name="L2_yaw_rate" joint="L2_hip_yaw"/>
    <jointvel name="L2_pitch_rate" joint="L2_hip_pitch"/>
    <jointvel name="L3_yaw_rate" joint="L3_hip_yaw"/>
    <jointvel name="L3_pitch_rate" joint="L3_hip_pitch"/>
    <jointvel name="L4_yaw_rate" joint="L4_hip_yaw"/>
    <jointvel name="L4_pitch_rate" joint="L4_hip_pitch"/>
    <jointvel name="R1_yaw_rate" joint="R1_hip_yaw"/>
    <jointvel name="R1_pitch_rate" joint="R1_hip_pitch"/>
    <jointvel name="R2_yaw_rate" joint="R2_hip_yaw"/>
    <jointvel name="R2_pitch_rate" joint="R2_hip_pitch"/>
    <jointvel name="R3_yaw_rate" joint="R3_hip_yaw"/>
    <jointvel name="R3_pitch_rate" joint="R3_hip_pitch"/>
    <jointvel name="R4_yaw_rate" joint="R4_hip_yaw"/>
    <jointvel name="R4_pitch_rate" joint="R4_hip_pitch"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0.11469 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
