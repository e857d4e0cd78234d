<!--
  Table tennis scene: the hanging Barrett WAM of wam.xml, the table, the net, the floor and a ball.

  Geometry in the robot-base frame of docs/frame.md#axes (origin at the WAM base, x along the net, y along the
  table with the opponent at negative y, z up; the values of ttjax.params.TableParams / BallParams):
    table top   z = -0.91, x in [-0.7625, 0.7625], y in [-3.91, -1.15] (a box 3 cm thick)
    net         plane y = -2.53, 0.144 m above the table top, overhanging 0.1525 m on each side
    floor       z = -1.67
    ball        radius 0.02 m, 2.7 g, on the free joint `ball_free`, starting at the centre ball-gun
                position (0, -4.11, -0.76)

  Simulation options: dt = 2 ms with MuJoCo's semi-implicit Euler (velocities first, then positions with the
  new velocities): the symplectic Euler of both papers ([K18] eq. 1), joint damping integrated implicitly.
  gravity = BallParams.gravity (-9.802 m/s^2). density = viscosity = 0: no MuJoCo aerodynamics, since
  ttjax's ball model adds drag and Magnus lift itself ([K18] eq. 9).

  Contacts (bits as in wam.xml: value 2 = arm, value 4 = ball environment):
    table top  contype 4, conaffinity 6: touched by the arm (2) and, when enabled, the ball (4).
    net, floor contype 4, conaffinity 4: the ball only.
    ball       contype 0, conaffinity 0: no MuJoCo contacts by default. ttjax's own event-based models
               handle table rebounds ([K18] eqs. 10-13), racket impacts (eqs. 14-16) and the net/floor, so
               the ball flies freely in MuJoCo. To let MuJoCo collide it with the table, net and floor
               instead, set the ball geom's contype and conaffinity to 4
               (ttjax.physics.scene.set_ball_contacts(model, True)); MuJoCo's soft contacts then need solref /
               solimp tuned to reproduce the restitution 0.883 and friction 0.102 of [K18] Table A.3.
  Friction combines by the maximum of the two geoms, so the table's 0.102 (= mu_t) governs ball-table
  contact and the arm's 0.8 governs arm-table contact. Soft contact keeps MuJoCo's default
  solref = (0.02, 1): a 20 ms, critically damped time constant, ten steps, well above the 2 dt stability floor.
-->
<mujoco model="ttjax_table_tennis">
  <include file="wam.xml"/>

  <option timestep="0.002" gravity="0 0 -9.802" integrator="Euler" density="0" viscosity="0"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <default>
    <default class="environment">
      <geom contype="4" conaffinity="4" condim="3" friction="0.102 0.005 0.0001"/>
      <default class="table">
        <geom type="box" conaffinity="6" rgba="0.05 0.20 0.45 1"/>
      </default>
      <default class="decor">
        <geom contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>
      </default>
    </default>
    <default class="ball">
      <geom type="sphere" contype="0" conaffinity="0" condim="3" friction="0.102 0.005 0.0001"
            rgba="1 0.55 0.1 1"/>
    </default>
  </default>

  <worldbody>
    <light name="overhead" pos="0 -2.5 2.0" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <camera name="side" pos="3.6 -2.3 0.2" xyaxes="0 1 0 -0.25 0 1"/>
    <camera name="behind_robot" pos="0 1.8 0.4" xyaxes="-1 0 0 0 -0.4 1"/>

    <geom name="floor" class="environment" type="plane" pos="0 0 -1.67" size="6 6 0.1" rgba="0.55 0.55 0.5 1"/>
    <!-- Top surface at z = -0.91: centre 0.015 below it. Centre y = y_edge - l_T / 2 = -2.53. -->
    <geom name="table_top" class="table" pos="0 -2.53 -0.925" size="0.7625 1.38 0.015"/>
    <!-- Net: half height 0.072 (0.144 m), half width 0.7625 + 0.1525, 2 mm thick. -->
    <geom name="net" class="environment" type="box" pos="0 -2.53 -0.838" size="0.915 0.001 0.072"
          rgba="0.1 0.1 0.1 0.6"/>
    <!-- Legs, display only. -->
    <geom name="leg_near_left" class="decor" type="box" pos="0.65 -1.3 -1.305" size="0.025 0.025 0.365"/>
    <geom name="leg_near_right" class="decor" type="box" pos="-0.65 -1.3 -1.305" size="0.025 0.025 0.365"/>
    <geom name="leg_far_left" class="decor" type="box" pos="0.65 -3.76 -1.305" size="0.025 0.025 0.365"/>
    <geom name="leg_far_right" class="decor" type="box" pos="-0.65 -3.76 -1.305" size="0.025 0.025 0.365"/>

    <body name="ball" pos="0 -4.11 -0.76">
      <freejoint name="ball_free"/>
      <!-- A hollow shell: I = 2/3 m r^2 = 7.2e-7 kg m^2 (a solid sphere would give 2/5 m r^2). -->
      <inertial pos="0 0 0" mass="0.0027" diaginertia="7.2e-7 7.2e-7 7.2e-7"/>
      <geom name="ball" class="ball" size="0.02"/>
    </body>
  </worldbody>

  <keyframe>
    <!-- Arm in the MPI "centre" posture (docs/frame.md#initial-postures), ball leaving the centre gun at its mean velocity. -->
    <key name="ready"
         qpos="0 0 0 1.5 -1.75 0 0  0 -4.11 -0.76 1 0 0 0"
         qvel="0 0 0 0 0 0 0  0 4.0 3.84 0 0 0"/>
  </keyframe>
</mujoco>
