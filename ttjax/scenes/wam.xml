<!--
  Barrett WAM, 7 DoF, hanging from a ceiling mount, holding a table tennis racket.

  Kinematics: the MPI Tuebingen chain of docs/robot.md#chain, the same one ttjax.physics.kinematics implements, so every
  body frame here coincides with a frame of ttjax.physics.kinematics.link_frames (tests/physics/test_scene.py checks this):
    wam_base   the mount at the origin, rotated by pi about x (rotation diag(1, -1, -1)): the arm hangs.
    wam_linkI  the frame after joint I: pos = the chain's translation t_I (WAMParams zsfe ... zwfe, m),
               orientation = the chain's fixed quarter turn (zaxis = joint I's axis in the parent frame),
               joint wam_jI turns about the local z axis through the body origin.
    racket     racket_offset = 0.30 m along link 7's z, same orientation as link 7.
  The racket normal of the chain is the racket body's local y axis. The site `racket_center` sits at the
  racket centre with its local **z axis = the racket normal** (zaxis="0 1 0"): site_xmat[:, 2] is the
  normal, site_xmat[:, 0] is link 7's x axis.

  Inertia: the Barrett "WAM Arm Inertial Specifications" datasheet (Barrett Technology, 7-DoF arm, the
  Oct 2007 mass-parameter release): mass, centre of mass and the inertia tensor about the centre of mass
  of each moving link, given there in Barrett's Denavit-Hartenberg link frames. Those DH frames are rigidly
  fixed to the same links as the chain's frames (all joint signs and zero offsets agree; the DH base frame is
  the chain's shoulder frame yawed by pi/2), so each value was moved into the body frame here by the fixed
  DH-to-chain transform: pos = R c + t, fullinertia = R I R^T (printed to 1e-8).
  docs/robot.md#mujoco-scene also quotes the masses the MPI parametric regression assigns to links 3-7 (3.539, 1.034,
  2.288, 0.257, 0.633 kg). They are not used: a regression only identifies combinations of parameters (it
  lumps links 1-2 altogether), so per-link values need not be physical and come without centres of mass or
  tensors; the datasheet set is complete and self-consistent. Links 3-7 total 7.75 kg in the regression and
  4.81 kg in the datasheet (5.01 kg with the racket below); links 1-7 total 19.46 kg in the datasheet.

  Joints: ranges = WAMParams q_min / q_max (rad, the MPI limits with their 0.05 rad slack).
    armature = reflected rotor inertia N^2 J_rotor of each joint's motor and cable transmission (kg m^2),
      the values of the public OpenRAVE Barrett WAM model ("rotorinertia"); it dominates the light wrist links
      and keeps their effective inertia, hence the explicit integrator, well conditioned at dt = 2 ms.
    damping = 0.005 s x torque_max (N m s / rad): viscous loss of the cable drives taking 5 % of a joint's
      torque limit at the 10 rad/s speed limit. An estimate (the datasheet gives no friction model), chosen
      small against the controller's own damping; change it freely.
  Actuators: one direct-drive `motor` per joint (gear 1, joint torque in N m), ctrlrange = +-torque_max
    = +-(75, 125, 39, 30, 3, 4, 1) N m (docs/robot.md#joint-limits), ctrllimited.

  Collision (primitive geoms sized to the WAM's housings and tubes; capsules so that MJX collides them with
  boxes and planes): contype/conaffinity bits, shared with scene.xml,
    bit 1 (value 2)  arm links: contype 2, conaffinity 0 -> they touch geoms whose conaffinity has bit 1 (the
                     table top), never each other, never the floor or the net (out of reach: the arm spans
                     1.57 m from the mount, the floor is 1.67 m below it and the net 2.53 m away).
    bit 2 (value 4)  ball environment (table, net, floor); the ball itself starts with contacts off.
  The racket blade (a cylinder) and the fixed base collide with nothing: ttjax's racket contact model
  ([K18] eqs. 14-16, contact set eq. 42) handles ball-racket impacts, MJX has no cylinder-box test, and the
  base never moves.
-->
<mujoco model="barrett_wam">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="wam">
      <joint type="hinge" axis="0 0 1" limited="true"/>
      <motor gear="1" ctrllimited="true"/>
      <!-- Arm-on-table contact: rubbery friction, default soft contact (solref 0.02 1: a 20 ms time
           constant, ten steps of 2 ms, critically damped), no rolling or torsional friction. -->
      <geom type="capsule" contype="2" conaffinity="0" condim="3" friction="0.8 0.005 0.0001"
            rgba="0.72 0.74 0.78 1"/>
      <default class="wam_static">
        <geom contype="0" conaffinity="0" rgba="0.35 0.36 0.40 1"/>
      </default>
      <default class="racket_blade">
        <!-- Visual and inertial only; ttjax computes ball-racket impacts itself. -->
        <geom type="cylinder" contype="0" conaffinity="0" rgba="0.80 0.08 0.08 1"/>
      </default>
      <default class="racket_handle">
        <geom rgba="0.55 0.38 0.20 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Mount at the origin; quat (0 1 0 0) = rotation by pi about x = diag(1, -1, -1). Static: its geoms
         are for display, and its geom-derived mass never enters the dynamics. -->
    <body name="wam_base" childclass="wam" pos="0 0 0" quat="0 1 0 0">
      <geom name="base_plate" class="wam_static" type="box" size="0.12 0.12 0.015" pos="0 0 0.015"/>
      <geom name="base_housing" class="wam_static" type="cylinder" fromto="0 0 0.03 0 0 0.11" size="0.09"/>

      <!-- Joint 1, shoulder yaw: t_1 = (0, 0, zsfe = 0.346). -->
      <body name="wam_link1" pos="0 0 0.346">
        <inertial mass="10.76768767" pos="0.00066489 -0.00443422 -0.12189039"
                  fullinertia="0.09046330 0.13488033 0.11328369 0.00012485 0.00068555 0.00213041"/>
        <joint name="wam_j1" range="-2.6 2.6" damping="0.375" armature="0.201"/>
        <geom name="shoulder_yaw" fromto="0 0 -0.21 0 0 -0.11" size="0.09"/>

        <!-- Joint 2, shoulder pitch: t_2 = 0, quarter turn Ry(-pi/2) (new z = parent -x). -->
        <body name="wam_link2" pos="0 0 0" zaxis="-1 0 0">
          <inertial mass="3.87493756" pos="0.01542114 -0.00236983 0.03105614"
                    fullinertia="0.01558906 0.02140958 0.01377875 0.00002461 -0.00181920 0.00027172"/>
          <joint name="wam_j2" range="-2.0 2.0" damping="0.625" armature="0.182"/>
          <geom name="shoulder_pitch" fromto="0 0 -0.09 0 0 0.09" size="0.08"/>

          <!-- Joint 3, upper-arm twist: t_3 = (zhr = 0.505, 0, 0), Ry(+pi/2). The upper arm runs along
               this frame's z from the shoulder (z = -0.505) to the elbow. -->
          <body name="wam_link3" pos="0.505 0 0" zaxis="1 0 0">
            <inertial mass="1.80228141" pos="-0.00003309 0.00674142 -0.16250770"
                      fullinertia="0.05927043 0.05911077 0.00324550 -0.00000738 -0.00001767 0.00249612"/>
            <joint name="wam_j3" range="-2.8 2.8" damping="0.195" armature="0.067"/>
            <geom name="upper_arm" fromto="0 0 -0.42 0 0 -0.04" size="0.06"/>

            <!-- Joint 4, elbow: t_4 = (0, yeb = 0.045, zeb = 0.045), Ry(-pi/2). The forearm runs along
                 this frame's x, offset by ywr = -0.045 in y, to the wrist at x = 0.3. -->
            <body name="wam_link4" pos="0 0.045 0.045" zaxis="-1 0 0">
              <inertial mass="2.40016804" pos="0.13271662 -0.04001488 -0.00022942"
                        fullinertia="0.00294463 0.01491672 0.01482922 -0.00150604 -0.00002109 0.00001741"/>
              <joint name="wam_j4" range="-0.9 3.1" damping="0.15" armature="0.034"/>
              <geom name="elbow" fromto="0 0 -0.05 0 0 0.05" size="0.055"/>
              <geom name="forearm" fromto="0.07 -0.045 0 0.22 -0.045 0" size="0.045"/>

              <!-- Joint 5, wrist yaw: t_5 = (zwr = 0.045, ywr = -0.045, 0), Ry(+pi/2); its axis is the
                   forearm axis, the wrist centre is zwfe = 0.255 further along it. -->
              <body name="wam_link5" pos="0.045 -0.045 0" zaxis="1 0 0">
                <inertial mass="0.12376019" pos="-0.00435824 0.00008921 0.24988783"
                          fullinertia="0.00006270 0.00005029 0.00007582 0.00000005 -0.00000359 -0.00000020"/>
                <joint name="wam_j5" range="-4.8 1.3" damping="0.015" armature="0.0033224"/>
                <geom name="wrist_yaw" fromto="0 0 0.2 0 0 0.22" size="0.045"/>

                <!-- Joint 6, wrist pitch: t_6 = (0, 0, zwfe = 0.255), Ry(-pi/2). -->
                <body name="wam_link6" pos="0 0 0.255" zaxis="-1 0 0">
                  <inertial mass="0.41797364" pos="0.02468336 -0.00012262 -0.01703194"
                            fullinertia="0.00045358 0.00055516 0.00024367 -0.00000074 -0.00004590 0.00000061"/>
                  <joint name="wam_j6" range="-1.6 1.6" damping="0.02" armature="0.0033224"/>
                  <geom name="wrist_pitch" fromto="0 0 -0.04 0 0 0.04" size="0.04"/>

                  <!-- Joint 7, wrist roll: t_7 = 0, Ry(+pi/2); the tool flange is 0.06 along z. -->
                  <body name="wam_link7" pos="0 0 0" zaxis="1 0 0">
                    <inertial mass="0.06864753" pos="-0.00016313 -0.00007974 0.05676448"
                              fullinertia="0.00003806 0.00003773 0.00007408 0.00000019 0 0"/>
                    <joint name="wam_j7" range="-2.2 2.2" damping="0.005" armature="0.000466939"/>
                    <geom name="flange" fromto="0 0 0.035 0 0 0.05" size="0.035"/>

                    <!-- Racket: racket_offset = 0.30 along link 7's z, link 7's orientation. The blade
                         lies in this frame's x-z plane (the handle along z), its normal is local y.
                         Masses are estimates of a typical competition racket (blade with two rubbers
                         0.15 kg) and its handle with the flange adapter (0.05 kg); inertia follows from
                         the two geoms. -->
                    <body name="racket" pos="0 0 0.30">
                      <geom name="racket_handle" class="racket_handle" fromto="0 0 -0.235 0 0 -0.085"
                            size="0.015" mass="0.05"/>
                      <geom name="racket_blade" class="racket_blade" zaxis="0 1 0" size="0.076 0.004"
                            mass="0.15"/>
                      <site name="racket_center" zaxis="0 1 0" size="0.01" rgba="1 1 0 1"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="wam_m1" class="wam" joint="wam_j1" ctrlrange="-75 75"/>
    <motor name="wam_m2" class="wam" joint="wam_j2" ctrlrange="-125 125"/>
    <motor name="wam_m3" class="wam" joint="wam_j3" ctrlrange="-39 39"/>
    <motor name="wam_m4" class="wam" joint="wam_j4" ctrlrange="-30 30"/>
    <motor name="wam_m5" class="wam" joint="wam_j5" ctrlrange="-3 3"/>
    <motor name="wam_m6" class="wam" joint="wam_j6" ctrlrange="-4 4"/>
    <motor name="wam_m7" class="wam" joint="wam_j7" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
