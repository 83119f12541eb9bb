# A robot arm draws a sketch (Section 4.3 and 5 of the paper: TEO, the default arm):
#   python -m torchrl_sketch.execute [robot=sapien|kinematic|plotter] [sketch.category="wine bottle"] [sketch.index=0]
#   python -m torchrl_sketch.execute arm=panda [board=auto]   # any arm of conf/arm/ (teo, panda, xarm_lite6)
#   python -m torchrl_sketch.execute sketch.file=my_drawing.svg    # or .png / .jpg line drawing, or .ndjson (entry sketch.index)
#   python -m torchrl_sketch.execute waypoints=path/to/waypoints.json   # {"canvas_size": 84, "waypoints": [[x, y, pen_down], ...]}
# Types and ranges: torchrl_sketch/config.py (ExecuteRoot). Outputs go to the Hydra run directory
# (override with hydra.run.dir=DIR).
defaults:
  - execute_schema
  - data: quickdraw
  - expert: default
  - robot: sapien     # execution backend: sapien (simulated) | kinematic (IK only) | plotter (files for a pen plotter)
  - arm: teo          # conf/arm/<arm>.yaml: URDF, marker mount, limits, collision links, board, camera views
  - board: arm        # arm: the board pose of the arm's config | auto: searched (board.json records it)
  - _self_

sketch:
  category: wine bottle   # a Quick, Draw! category under data.root
  index: 0                # drawing index in the category file (file order), or entry of an ndjson sketch.file
  file: null              # the user's own sketch: .ndjson, .svg, .png, .jpg (relative to the working directory)
policy: agent             # waypoint source: agent = the trained agent; expert = the closed-loop expert
checkpoint: checkpoints/agent_dqn.pt   # the agent (relative to the repository root)
lookahead_candidates: 1   # 1: the agent moves greedily (argmax Q); K > 1: each move the best of its top K by rollouts
lookahead_moves: null     # with K > 1: null plans every move; N plans the first N moves only
max_moves: 150            # the agent's total_strokes (Table 2 / SketchEnv)
waypoints: null           # a waypoints.json file replaces sketch + policy
seed: 0                   # the environment's seed (the greedy agent itself is deterministic)
device: cpu               # where the agent runs
threads: 1                # torch.set_num_threads (small batched tensors: one thread is fastest)

hydra:
  run:
    dir: outputs/execute/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
