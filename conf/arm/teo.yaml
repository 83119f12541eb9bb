# TEO's right arm (trunk fixed) holding a whiteboard marker in its Lacquey Fetch hand: robots/teo/README.md.
# Types and checks: torchrl_sketch/config.py (ArmConfig, arm_errors); these values are the only defaults.
# Frames: the URDF's root RootWaist (X forward, Y left, Z up; 0.845 m above the floor).
defaults:
  - schema
  - _self_

name: teo
description: TEO's right arm
urdf: robots/teo/teo.urdf     # relative to the repository root
base_link: RootWaist          # the chain (IK, trajectory) runs from here ...
flange_link: RightArmTCP_link # ... to the hand's TCP, where the marker is grasped

# The marker, added to the URDF at the flange: a cylinder along the flange's z axis (after rpy_deg).
marker:
  xyz: [0.0, 0.0, 0.0]    # grasp point in the flange frame (m)
  rpy_deg: [0.0, 0.0, 0.0]
  length: 0.10            # grasp point to felt tip (m); the tip is the link marker_tip
  back: 0.03              # body behind the grasp point (m)
  radius: 0.009
  felt_length: 0.01       # the felt tip has no collision shape (ink comes from its distance to the board)
  mass: 0.015

# The real robot's soft limits (id15..id20-ipos.ini) and maxVel (common-ipos.ini), chain order:
# shoulder pitch, shoulder roll, shoulder yaw, elbow pitch, wrist yaw, wrist pitch.
joints:
  lower_deg: [-98.1, -75.5, -80.1, -99.6, -80.4, -115.1]
  upper_deg: [106.0, 22.4, 57.0, 98.4, 99.6, 44.7]
  max_speed_deg_s: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
  max_acceleration_deg_s2: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0]  # not in the sources: an assumption
home_deg: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # arm hanging down: the first IK start

collision:
  fixed_links: [RootWaist, FrontalTrunk]  # the pelvis and torso: the arm and marker must not touch them (nor the board)
floor_z: -0.845                           # m, in the root frame

# Whiteboard in the root frame. The paper gives no board pose: this one lies inside the arm's
# reachable patch with the marker within 20 deg of the normal: 0.60 m in front of the pelvis axis,
# 0.40 m to the right (in front of the right shoulder, y = -0.347), centre 1.05 m above the floor.
board:
  centre: [0.60, -0.40, 0.205]  # centre of the drawing area on the drawn surface (m)
  normal: [-1.0, 0.0, 0.0]      # out of the drawn face, towards the robot
  up: [0.0, 0.0, 1.0]           # canvas up; canvas right = up x normal = -Y (robot's right)
  size: [0.60, 0.45]            # board width, height (m)
  thickness: 0.02
  search_regions:               # board=auto puts the board centre inside this box (m), upright only:
    vertical:                   # a standing humanoid draws on an upright board
      min: [0.40, -0.60, 0.00]
      max: [0.70, -0.20, 0.40]
  base_clearance: 0.30          # board=auto: no part of the board nearer the root's vertical axis (m)

# Camera views in the board frame: offsets from the board centre along (canvas right, canvas down,
# out of the drawn face), metres.
views:
  - name: over_the_shoulder   # behind and above TEO's right shoulder: the arm and the board
    eye: [0.40, -0.745, 0.95]
    target: [0.0, 0.025, 0.08]
    fov_deg: 45.0
  - name: facing_the_board    # in front of TEO, below and beside the arm: the drawn face and its ink
    eye: [-0.14, 0.305, 0.40]
    target: [0.02, 0.0, 0.0]
    fov_deg: 45.0
