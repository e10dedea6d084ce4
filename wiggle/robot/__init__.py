"""The remote robot in simulation (DESIGN.md section 9; the optional ``sim`` extra, MuJoCo).

A 7-joint arm loaded from MJCF (the shipped Panda or the user's), its kinematics and
operational-space inertia, inverse kinematics along a trajectory, the Cartesian impedance
law of franka_example_controllers and Mayr's controller, and the probes that measure what the
arm realises. May import the shared ground, ``method`` and ``files``; MuJoCo only through
:mod:`wiggle.robot.engine`.
"""
