<!--
  Franka Emika Panda (FER) for wiggle simulate: 7 torque-controlled joints, a Franka Hand as a
  rigid mass, and the tool point "end_effector". Written for wiggle from published facts:

  * Kinematics: Franka's documented Denavit-Hartenberg table (Craig's convention, a_{i-1},
    d_i, alpha_{i-1}): a = 0, 0, 0, 0.0825, -0.0825, 0, 0.088 m; d = 0.333, 0, 0.316, 0,
    0.384, 0, 0 m; alpha = 0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2; flange d = 0.107 m. Each
    body i sits at pos = (a, -sin(alpha) d, cos(alpha) d), quat = rotation about x by alpha,
    and turns about its own z.
  * Limits: Franka's "Limits for Panda" (q_min, q_max in rad; torque 87 N m joints 1-4,
    12 N m joints 5-7; velocity 2.175 / 2.61 rad/s, kept by wiggle's controller check).
  * Inertials of links 1-7: the dynamic identification of Gaz, Cognetti, Oliva, Robuffo
    Giordano and De Luca (IEEE RA-L 4(4), 2019) as franka_ros publishes it (inertial.yaml),
    each in its link's frame; fullinertia order xx yy zz xy xz yz (kg m^2). The hand: 0.73 kg.
  * Joint friction (off unless wiggle simulate asks for it): dry (Coulomb) friction at half
    of the amplitude phi_1 of Gaz et al.'s identified sigmoid friction, per joint, in N m.
  * Armature 0.1 kg m^2 per joint: the reflected rotor inertia, which the identification
    leaves out (MuJoCo Menagerie's Panda uses the same value).

  Geometry is capsules, visual only (no contacts). Gravity is on; the controller compensates
  it (the engine does not). Conventions: SI units, MuJoCo quaternions (w, x, y, z) in this
  file only; wiggle's own files use (x, y, z, w).
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast"/>
  <default>
    <joint armature="0.1" damping="0"/>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.92 0.92 0.95 1" group="1"/>
    <site group="2"/>
  </default>
  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.93 0.95 0.98" rgb2="0.72 0.76 0.82" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.83 0.85" rgb2="0.74 0.75 0.78" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="6 6"/>
  </asset>
  <worldbody>
    <light pos="0.6 -1.2 2.0" dir="-0.3 0.6 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="1.5 1.5 0.02" material="floor" group="0"/>
    <body name="link0">
      <inertial pos="-0.041018 -0.00014 0.049974" mass="0.629769" fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom fromto="0 0 0.03 0 0 0.2" size="0.07"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973" frictionloss="0.273075"/>
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684" fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <geom fromto="0 0 -0.13 0 0 0.02" size="0.06"/>
        <body name="link2" quat="0.707106781 -0.707106781 0 0">
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628" frictionloss="0.43612"/>
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926" fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <geom fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <geom fromto="0 0 0 0 -0.2 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.707106781 0.707106781 0 0">
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973" frictionloss="0.32034"/>
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604" fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <geom fromto="0 0 -0.12 0 0 0" size="0.06"/>
            <geom fromto="0 0 0 0.0825 0 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" quat="0.707106781 0.707106781 0 0">
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698" frictionloss="0.6397"/>
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <geom fromto="0 0 -0.05 0 0 0.05" size="0.055"/>
              <geom fromto="0 0 0 -0.0825 0.12 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.707106781 -0.707106781 0 0">
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973" frictionloss="0.41952"/>
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <geom fromto="0 0 -0.26 0 0 -0.02" size="0.05"/>
                <geom fromto="0 0.08 -0.15 0 0.08 -0.02" size="0.03"/>
                <body name="link6" quat="0.707106781 0.707106781 0 0">
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525" frictionloss="0.151505"/>
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <geom fromto="0 0 -0.04 0 0 0.03" size="0.05"/>
                  <geom fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="0.707106781 0.707106781 0 0">
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973" frictionloss="0.282445"/>
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <geom fromto="0 0 -0.03 0 0 0.09" size="0.045"/>
                    <site name="flange" pos="0 0 0.107"/>
                    <body name="hand" pos="0 0 0.107" quat="0.923879533 0 0 -0.382683432">
                      <inertial pos="-0.01 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                      <geom type="box" pos="0 0 0.03" size="0.025 0.1 0.03" rgba="0.25 0.25 0.28 1"/>
                      <geom type="box" pos="0 0.02 0.08" size="0.008 0.008 0.025" rgba="0.25 0.25 0.28 1"/>
                      <geom type="box" pos="0 -0.02 0.08" size="0.008 0.008 0.025" rgba="0.25 0.25 0.28 1"/>
                      <site name="end_effector" pos="0 0 0.1034" size="0.01" rgba="1 0.4 0 1"/>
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
    <motor name="joint1" joint="joint1" ctrlrange="-87 87"/>
    <motor name="joint2" joint="joint2" ctrlrange="-87 87"/>
    <motor name="joint3" joint="joint3" ctrlrange="-87 87"/>
    <motor name="joint4" joint="joint4" ctrlrange="-87 87"/>
    <motor name="joint5" joint="joint5" ctrlrange="-12 12"/>
    <motor name="joint6" joint="joint6" ctrlrange="-12 12"/>
    <motor name="joint7" joint="joint7" ctrlrange="-12 12"/>
  </actuator>
  <keyframe>
    <!-- Franka's "ready" pose: the nullspace target of wiggle's controller -->
    <key name="ready" qpos="0 -0.785398163 0 -2.35619449 0 1.570796327 0.785398163"/>
  </keyframe>
</mujoco>
