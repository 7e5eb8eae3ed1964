<mujoco model="gripper6">
  <!--
    Six-finger gripper on a Cartesian x/y/z stage.

    Frames: world z is up; the stage joints read the tool-centre point (site "tcp", the centre of the
    finger-tip circle) directly: stage_x/stage_y in metres in the world frame, stage_z in metres above
    the world origin. The six fingers slide radially on one shared mechanism (joint equalities), so the
    single actuator "width" commands the opening width in MILLIMETRES: the diameter of the circle
    through the inner finger faces.
  -->
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="gripper6">
      <joint armature="0.01" damping="0"/>
      <default class="visual">
        <geom type="box" contype="0" conaffinity="0" group="2" density="0"/>
        <!-- Finger pad: 6 mm radial x 10 mm tangential x 90 mm long, its inner face on the finger
             body's origin, its tip 90 mm below the palm origin (at the tcp height). -->
        <default class="finger_visual">
          <geom size="0.003 0.005 0.045" pos="0.003 0 -0.045" material="finger"/>
          <!-- Hook at the fingertip: 8 mm inward (radial), 10 mm wide, 3 mm thick. -->
          <default class="hook_visual">
            <geom size="0.004 0.005 0.0015" pos="-0.004 0 -0.0885"/>
          </default>
        </default>
      </default>
      <!-- Collision geometry: bit 1 = gripper, collides with the strips and the bin (bit 0) only,
           so the six fingers never collide with each other or with the palm. The finger pad and
           hook are the visual ones (same size and pos, checked by tests/test_assets.py). -->
      <default class="collision">
        <geom type="box" contype="2" conaffinity="1" group="3" friction="1.0 0.005 0.0001"
              solref="0.004 1" condim="3"/>
        <default class="finger_collision">
          <geom size="0.003 0.005 0.045" pos="0.003 0 -0.045"/>
          <default class="hook_collision">
            <geom size="0.004 0.005 0.0015" pos="-0.004 0 -0.0885"/>
          </default>
        </default>
      </default>
      <!-- Armature = reflected inertia of the drives (ball screws, gear motors). It also keeps the
           stiff servos stable at the 4 ms timestep of the pile scenes. -->
      <default class="stage">
        <joint type="slide" damping="50" armature="1.0"/>
      </default>
      <!-- Finger bodies (childclass): each is turned about z so that its x axis points radially out. -->
      <default class="finger">
        <!-- Finger joint q: radius of the inner finger face from the gripper axis (m). -->
        <joint type="slide" axis="1 0 0" range="0.010 0.046" damping="2" armature="0.05"/>
        <!-- fingertip_k: the inner face of the fingertip, at the tcp height. -->
        <site pos="0 0 -0.09" size="0.002" rgba="0 1 0 1" group="4"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="aluminium" rgba="0.72 0.74 0.78 1"/>
    <material name="dark" rgba="0.15 0.15 0.17 1"/>
    <material name="finger" rgba="0.95 0.55 0.10 1"/>
  </asset>

  <worldbody>
    <!-- The model pose has the tcp 0.25 m above the origin, on the axis; stage_z ref=0.25 makes its qpos the tcp height. -->
    <body name="carriage_x" pos="0 0 0.25" childclass="gripper6">
      <joint name="stage_x" class="stage" axis="1 0 0" range="-0.20 0.20"/>
      <inertial pos="0 0 0.12" mass="2.0" diaginertia="0.02 0.02 0.02"/>
      <body name="carriage_y">
        <joint name="stage_y" class="stage" axis="0 1 0" range="-0.20 0.20"/>
        <inertial pos="0 0 0.12" mass="1.0" diaginertia="0.01 0.01 0.01"/>
        <body name="carriage_z">
          <joint name="stage_z" class="stage" axis="0 0 1" ref="0.25" range="0.0 0.45"/>
          <inertial pos="0 0 0.15" mass="0.5" diaginertia="0.005 0.005 0.005"/>
          <geom class="visual" type="cylinder" size="0.012 0.05" pos="0 0 0.176" material="aluminium"/>
          <!-- The palm is a separate, welded body so that the F/T site measures the load carried from
               the z carriage into the gripper. -->
          <body name="palm" pos="0 0 0.09">
            <inertial pos="0 0 0.02" mass="0.4" diaginertia="0.0008 0.0008 0.0012"/>
            <site name="ft" pos="0 0 0.036" size="0.01" rgba="0 0.6 1 1" group="4"/>
            <geom class="visual" type="cylinder" size="0.065 0.012" pos="0 0 0.012" material="dark"/>
            <geom class="visual" type="cylinder" size="0.03 0.006" pos="0 0 0.030" material="aluminium"/>
            <site name="tcp" pos="0 0 -0.09" size="0.004" rgba="1 0 0 1" group="4"/>
            <!-- Fingers: pads 10 mm wide (tangential), 6 mm thick (radial), 90 mm long; tips 90 mm
                 below the palm origin, at the tcp height. Each tip carries an 8 mm inward hook (3 mm
                 thick) that slides under the strips as the fingers close: the gripper grapples, it does
                 not only pinch by friction. -->
            <body name="finger_0" euler="0 0 0" childclass="finger">
              <joint name="finger_0"/>
              <inertial pos="0.003 0 -0.045" mass="0.02" diaginertia="1.5e-5 1.5e-5 1e-6"/>
              <geom name="finger_0" class="finger_collision"/>
              <geom class="finger_visual"/>
              <geom name="hook_0" class="hook_collision"/>
              <geom class="hook_visual"/>
              <site name="fingertip_0"/>
            </body>
            <body name="finger_1" euler="0 0 1.0471975511965976" childclass="finger">
              <joint name="finger_1"/>
              <inertial pos="0.003 0 -0.045" mass="0.02" diaginertia="1.5e-5 1.5e-5 1e-6"/>
              <geom name="finger_1" class="finger_collision"/>
              <geom class="finger_visual"/>
              <geom name="hook_1" class="hook_collision"/>
              <geom class="hook_visual"/>
              <site name="fingertip_1"/>
            </body>
            <body name="finger_2" euler="0 0 2.0943951023931953" childclass="finger">
              <joint name="finger_2"/>
              <inertial pos="0.003 0 -0.045" mass="0.02" diaginertia="1.5e-5 1.5e-5 1e-6"/>
              <geom name="finger_2" class="finger_collision"/>
              <geom class="finger_visual"/>
              <geom name="hook_2" class="hook_collision"/>
              <geom class="hook_visual"/>
              <site name="fingertip_2"/>
            </body>
            <body name="finger_3" euler="0 0 3.141592653589793" childclass="finger">
              <joint name="finger_3"/>
              <inertial pos="0.003 0 -0.045" mass="0.02" diaginertia="1.5e-5 1.5e-5 1e-6"/>
              <geom name="finger_3" class="finger_collision"/>
              <geom class="finger_visual"/>
              <geom name="hook_3" class="hook_collision"/>
              <geom class="hook_visual"/>
              <site name="fingertip_3"/>
            </body>
            <body name="finger_4" euler="0 0 4.1887902047863905" childclass="finger">
              <joint name="finger_4"/>
              <inertial pos="0.003 0 -0.045" mass="0.02" diaginertia="1.5e-5 1.5e-5 1e-6"/>
              <geom name="finger_4" class="finger_collision"/>
              <geom class="finger_visual"/>
              <geom name="hook_4" class="hook_collision"/>
              <geom class="hook_visual"/>
              <site name="fingertip_4"/>
            </body>
            <body name="finger_5" euler="0 0 5.235987755982989" childclass="finger">
              <joint name="finger_5"/>
              <inertial pos="0.003 0 -0.045" mass="0.02" diaginertia="1.5e-5 1.5e-5 1e-6"/>
              <geom name="finger_5" class="finger_collision"/>
              <geom class="finger_visual"/>
              <geom name="hook_5" class="hook_collision"/>
              <geom class="hook_visual"/>
              <site name="fingertip_5"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- One shared closing mechanism: fingers 1-5 follow finger 0 rigidly. -->
    <joint joint1="finger_1" joint2="finger_0"/>
    <joint joint1="finger_2" joint2="finger_0"/>
    <joint joint1="finger_3" joint2="finger_0"/>
    <joint joint1="finger_4" joint2="finger_0"/>
    <joint joint1="finger_5" joint2="finger_0"/>
  </equality>

  <tendon>
    <!-- Opening width in mm = 2 * 1000 * finger radius. -->
    <fixed name="width_mm">
      <joint joint="finger_0" coef="2000"/>
    </fixed>
  </tendon>

  <actuator>
    <!-- Stage servos: kp in N/m, force limits of a small belt/ball-screw Cartesian robot. -->
    <position name="stage_x" joint="stage_x" kp="20000" kv="400" ctrlrange="-0.20 0.20" forcerange="-100 100"/>
    <position name="stage_y" joint="stage_y" kp="20000" kv="400" ctrlrange="-0.20 0.20" forcerange="-100 100"/>
    <position name="stage_z" joint="stage_z" kp="40000" kv="600" ctrlrange="0.0 0.45" forcerange="-200 200"/>
    <!-- Width servo on the width tendon (length unit: mm). kp = 0.0025 N/mm of length acts as
         2000 * 0.0025 * 2000 = 10 kN/m radial stiffness on the finger mechanism, kv near critical
         damping for the six fingers plus drive armature; forcerange +/-0.005 N on
         the tendon is +/-10 N radial force shared by the six fingers (about 1.7 N per finger), the
         grip of a small servo gripper: enough to hold 80 g of rubber (mu 0.8) without crushing it. -->
    <position name="width" tendon="width_mm" kp="0.0025" kv="0.00003" ctrlrange="20 92" forcerange="-0.005 0.005"/>
  </actuator>

  <sensor>
    <force name="wrist_force" site="ft"/>
    <torque name="wrist_torque" site="ft"/>
    <actuatorfrc name="stage_z_force" actuator="stage_z"/>
    <tendonpos name="width_mm" tendon="width_mm"/>
    <framepos name="tcp_pos" objtype="site" objname="tcp"/>
  </sensor>
</mujoco>
