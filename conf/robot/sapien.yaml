# TEO's right arm in SAPIEN 3: IK as in robot/kinematic, then PD joint-trajectory following, ink,
# collision checks and two camera views.
defaults:
  - kinematic
  - _self_

name: sapien
simulate: true

sim:
  timestep: 0.002           # s (500 Hz physics)
  stiffness: 4000.0         # joint PD drive, N m / rad
  damping: 200.0            # N m s / rad
  force_limit: 300.0        # N m
  joint_speed_limit_deg: 50.0  # TEO's maxVel (common-ipos.ini); trajectory interpolation cap
  draw_speed: 0.04          # m/s tip speed cap while drawing
  travel_speed: 0.15        # m/s tip speed cap for pen-up moves, lifts and touch-downs
  settle_time: 0.3          # s held at the end
  ink_threshold: ${robot.ink_threshold}
  image_size: ${robot.image_size}
  render: auto              # auto (when a Vulkan device exists) | on (required: fails at once without one) | off
  camera_width: 640         # pixels of each view; the video shows the views side by side
  camera_height: 480
  camera_fps: 10.0          # frames per simulated second
  ink_texture_size: 1024    # pixels across the drawing area of the ink shown on the board
  views:                    # root frame (X forward, Y left, Z up), metres
    - name: over_the_shoulder   # behind and above TEO's right shoulder: the arm and the board
      eye: [-0.35, -0.80, 0.95]
      target: [0.52, -0.40, 0.18]
      fov_deg: 45.0
    - name: facing_the_board    # in front of TEO, below and beside the arm: the drawn face and its ink
      eye: [0.20, -0.26, -0.10]
      target: [0.60, -0.42, 0.205]
      fov_deg: 45.0
