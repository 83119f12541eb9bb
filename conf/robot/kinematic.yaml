# IK only (no simulation): the executed sketch is the forward kinematics of the IK solution, for any
# arm (conf/arm/, the board in conf/board/).
# Types and ranges: torchrl_sketch/config.py (RobotConfig); these values are the only defaults.
defaults:
  - schema
  - _self_

name: kinematic
simulate: false

# Robot cartesian gridmap (Eq. 7): cells l1 x l1 x l2.
gridmap:
  cell_size: 0.003   # l1, metres per canvas pixel: the 84 px canvas spans 0.252 m
  pen_lift: 0.02     # l2, marker lifted this far off the surface for pen-up moves
  retreat: 0.10      # m: after the last stroke the marker lifts and backs off this far in front of the board centre
  max_segment: 0.016 # m: longer moves are split, so the joint path between IK solutions stays on the line (5 px: 15 mm)

ik:
  max_tilt_deg: 20.0        # marker axis within this cone around the board normal (free inside)
  position_tolerance: 0.001 # m; a target missed by more is unreachable
  tilt_tolerance_deg: 0.5
  iterations: 40
  sweeps: 4
  damping: 0.01
  max_step_rad: 0.3
  posture_gain: 0.5         # null-space pull towards the seed / the path neighbours
  smoothing_iterations: 10  # final passes that even out joint steps along the path
  tilt_weight: 0.3
  seed_restarts: 16
  seed: 0
  on_unreachable: raise     # raise | warn

# The joint path is timed within the arm's joint speed and acceleration limits (conf/arm/) and these
# tip speed caps: trajectory.json, which robot=sapien follows.
trajectory:
  draw_speed: 0.04    # m/s tip speed cap while drawing
  travel_speed: 0.15  # m/s tip speed cap for pen-up moves, lifts and touch-downs

sim: null             # robot=sapien adds the simulation settings
ink_threshold: 0.002  # m: tip height above the surface that still inks
image_size: 512       # side of the high-resolution executed-sketch image
