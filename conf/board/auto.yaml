# board=auto: search a board pose in front of the arm (arm.board.orientations, arm.board.search_region)
# where the whole drawing area, grown by `margin`, is reachable with the marker inside the IK tilt cone
# narrowed by `tilt_margin_deg`; the pose chosen is printed and written to board.json. Giving
# board.centre, board.normal and board.up places the board there instead (an explicit pose wins).
# Types: torchrl_sketch/config.py (BoardConfig, BoardSearchSchema).
defaults:
  - schema
  - _self_

placement: auto
centre: null
normal: null
up: null
size: ${arm.board.size}
thickness: ${arm.board.thickness}
search:
  step: 0.05             # m between candidate centres in the search region
  margin: 0.02           # m added around the drawing area
  tilt_margin_deg: 5.0   # the marker stays this far inside robot.ik.max_tilt_deg at the checked points
  restarts: 8            # IK starts (home posture + random) at each candidate's centre
  iterations: 60         # LM iterations per check
