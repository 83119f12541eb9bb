# TEO's right arm in SAPIEN 3: IK as in robot/kinematic, then PD joint-trajectory following and ink.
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
  draw_speed: 0.04          # m/s tip speed cap while drawing (PD tracking lag stays sub-mm)
  travel_speed: 0.15        # m/s tip speed cap for pen-up moves, lifts and touch-downs
  settle_time: 0.3          # s held at the end
  ink_threshold: ${robot.ink_threshold}
  image_size: ${robot.image_size}
  render: auto              # auto (when a Vulkan device exists) | on (required) | off
  camera_width: 320
  camera_height: 240
  camera_fps: 10.0          # frames per simulated second
  camera_eye: [-0.35, -1.25, 0.75]  # behind the robot's right, looking at the board
