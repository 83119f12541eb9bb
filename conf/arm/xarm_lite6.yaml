# UFactory xArm Lite 6 with a marker in a holder on its flange: robots/xarm_lite6/README.md.
# Types and checks: torchrl_sketch/config.py (ArmConfig, arm_errors); these values are the only
# defaults. Frames: the URDF's root link_base (X forward, Y left, Z up; on the table).
defaults:
  - schema
  - _self_

name: xarm_lite6
description: the UFactory xArm Lite 6
urdf: robots/xarm_lite6/xarm_lite6.urdf
base_link: link_base
flange_link: link_eef       # the tool flange

marker:
  xyz: [0.0, 0.0, 0.0]      # the holder on the flange, the marker along the flange's z axis
  rpy_deg: [0.0, 0.0, 0.0]
  length: 0.11              # flange to felt tip (m)
  back: 0.0
  radius: 0.009
  felt_length: 0.01
  mass: 0.015

# xarm_description lite6.urdf.xacro (position limits; joints 1, 4, 6 kept to one turn either way) and
# xarm_moveit_config lite6 joint_limits.yaml (max_velocity 2.14 rad/s); the packages set no
# acceleration limit: 100 deg/s^2 is an assumption.
joints:
  lower_deg: [-180.0, -150.0, -3.5, -180.0, -124.0, -180.0]
  upper_deg: [180.0, 150.0, 300.0, 180.0, 124.0, 180.0]
  max_speed_deg_s: [122.6, 122.6, 122.6, 122.6, 122.6, 122.6]
  max_acceleration_deg_s2: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
home_deg: [0.0, 30.0, 90.0, 0.0, 60.0, 0.0]  # the flange points down, 0.34 m in front of the base

collision:
  fixed_links: [link_base]
floor_z: 0.0

board:
  centre: [0.30, 0.0, 0.02]
  normal: [0.0, 0.0, 1.0]
  up: [1.0, 0.0, 0.0]
  size: [0.36, 0.36]
  thickness: 0.02
  search_regions:
    horizontal:
      min: [0.15, -0.25, 0.02]
      max: [0.45, 0.25, 0.02]
    vertical:
      min: [0.25, -0.25, 0.15]
      max: [0.55, 0.25, 0.50]
  base_clearance: 0.10

views:
  - name: behind_the_arm
    eye: [0.40, 0.80, 0.65]
    target: [0.0, 0.06, 0.08]
    fov_deg: 45.0
  - name: facing_the_board
    eye: [-0.08, -0.42, 0.55]
    target: [0.0, 0.0, 0.0]
    fov_deg: 45.0
