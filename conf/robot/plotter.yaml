# A pen plotter instead of TEO: the agent's strokes laid out on paper and written as plot.svg (mm),
# plot.hpgl and plot.gcode through vpype; no arm, no simulation, no Vulkan device.
#   python -m torchrl_sketch.execute robot=plotter [robot.plot.paper=a3] [robot.plot.linesort=true]
# Types and allowed values: torchrl_sketch/config.py (PlotterConfig); these values are the only defaults.
defaults:
  - plotter_schema
  - _self_

name: plotter

plot:
  paper: a4               # a3 | a4 | a5 | letter | custom (then size_mm)
  orientation: portrait   # portrait | landscape
  size_mm: null           # [width, height] of paper=custom, in mm (turned to the orientation)
  margin_mm: 20.0         # the drawing is scaled, aspect kept, to fill the paper inside this margin, centred
  linesort: false         # false: the agent's stroke order (its human-like part); true: vpype's linesort (less pen-up travel)
  pen_width_mm: 0.5       # stroke width shown in plot.svg

  hpgl:
    device: generic       # generic (0.025 mm units, origin bottom-left) | hp7475a | hp7440a | hp7550 | dxy | sketchmate | artisan | dmp_161
    velocity_cm_s: null   # VS pen speed, whole cm/s (null: the plotter's own)

  # plot.gcode: start, then per stroke travel (pen up) -> pen_down -> draw moves -> pen_up, then end.
  # Absolute millimetres; the defaults suit GRBL with a servo pen (M3 S<angle>, G4 P<seconds> dwell).
  gcode:
    start: ["G21", "G90"]               # millimetres, absolute coordinates
    pen_up: ["M3 S0", "G4 P0.15"]
    pen_down: ["M3 S90", "G4 P0.15"]
    end: ["G0 X0 Y0"]                   # back to the origin, pen up
    draw_feed_mm_min: 1500.0            # F of the pen-down moves
    travel_feed_mm_min: 4000.0          # F of the pen-up moves between strokes
    vertical_flip: true                 # Y up from the paper's bottom-left corner (G-code convention); false: SVG's Y down
