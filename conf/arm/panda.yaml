# Franka Emika Panda (franka_description's "fer") with the Franka Hand, its fingers closed on a
# whiteboard marker: robots/panda/README.md. Types and checks: torchrl_sketch/config.py (ArmConfig,
# arm_errors); these values are the only defaults. Frames: the URDF's root "base" (the base plate on
# the table: X forward, Y left, Z up).
defaults:
  - schema
  - _self_

name: panda
description: the Franka Emika Panda
urdf: robots/panda/panda.urdf
base_link: base
flange_link: fer_hand_tcp   # between the fingertips, 0.1034 m beyond the hand flange

# The marker, added to the URDF at the flange link, along its z axis (out of the hand).
marker:
  xyz: [0.0, 0.0, 0.0]      # grasped between the fingertips (the fingers are fixed 9 mm apart, closed on it)
  rpy_deg: [0.0, 0.0, 0.0]
  length: 0.10              # grasp point to felt tip (m)
  back: 0.03                # body behind the grasp point, between the fingers (m)
  radius: 0.009
  felt_length: 0.01
  mass: 0.015

# franka_description robots/fer/joint_limits.yaml (position, velocity), rounded inwards; accelerations:
# the Panda's documented joint limits (15, 7.5, 10, 12.5, 15, 20, 20 rad/s^2) at one tenth, as the
# drawing needs no more and the simulated PD drives follow gentler profiles closer.
joints:
  lower_deg: [-166.0, -101.0, -166.0, -176.0, -166.0, -1.0, -166.0]
  upper_deg: [166.0, 101.0, 166.0, -4.0, 166.0, 215.0, 166.0]
  max_speed_deg_s: [124.6, 124.6, 124.6, 124.6, 149.5, 149.5, 149.5]
  max_acceleration_deg_s2: [85.9, 43.0, 57.3, 71.6, 85.9, 114.6, 114.6]
home_deg: [0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0]  # franka's "ready" posture: the hand points down

collision:
  fixed_links: [fer_link0]  # the base: the moving links and the marker must not touch it (nor the board)
floor_z: 0.0                # the table the Panda stands on

# A board lying on the table in front of the Panda (2 cm thick): canvas up points away from the base.
board:
  centre: [0.50, 0.0, 0.02]
  normal: [0.0, 0.0, 1.0]
  up: [1.0, 0.0, 0.0]
  size: [0.45, 0.45]
  thickness: 0.02
  search_regions:             # board=auto puts the board centre inside these boxes (m)
    horizontal:               # lying on the table
      min: [0.30, -0.30, 0.02]
      max: [0.75, 0.30, 0.02]
    vertical:                 # standing on the table, facing the arm
      min: [0.40, -0.30, 0.25]
      max: [0.80, 0.30, 0.70]
  base_clearance: 0.15

# Camera views in the board frame: offsets from the board centre along (canvas right, canvas down,
# out of the drawn face), metres.
views:
  - name: behind_the_arm      # behind and above the base, beside the arm: the arm and the board
    eye: [0.55, 1.05, 0.85]
    target: [0.0, 0.08, 0.10]
    fov_deg: 45.0
  - name: facing_the_board    # above the far edge of the board, looking down at the ink
    eye: [-0.10, -0.55, 0.70]
    target: [0.0, 0.0, 0.0]
    fov_deg: 45.0
