# SAPIEN 3, for any arm (conf/arm/): IK as in robot/kinematic, a time-parameterised joint trajectory
# within the arm's speed and acceleration limits (trajectory.json), PD following, ink, collision checks
# and the arm's two camera views.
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
  settle_time: 0.3          # s held at the end
  ink_threshold: ${robot.ink_threshold}
  image_size: ${robot.image_size}
  render: auto              # auto (when a Vulkan device exists) | on (required: fails at once without one) | off
  camera_width: 640         # pixels of each view; the video shows the views side by side
  camera_height: 480
  camera_fps: 10.0          # frames per simulated second
  ink_texture_size: 1024    # pixels across the drawing area of the ink shown on the board
