# Sketch with TEO in the browser: python -m torchrl_sketch.serve [port=8000] [host=127.0.0.1]
#   A person draws, the classifier guesses, the agent redraws it and TEO executes it (robot jobs).
#   Robot jobs write into <run dir>/jobs/<id>/ (override the run dir with hydra.run.dir=DIR).
defaults:
  - serve_schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

host: 127.0.0.1
port: 8000                # 0: any free port
seed: 0                   # the agent is deterministic, greedy or planning; seeds Python, NumPy and torch all the same
device: cpu               # cpu | cuda: where the agent and the classifier run
threads: 1                # torch.set_num_threads of the server process

# Relative paths are relative to the repository root.
checkpoint: checkpoints/agent_dqn.pt               # the agent that redraws (load_agent)
classifier:
  checkpoint: checkpoints/classifier_all.pt        # the classifier that guesses (load_classifier): all 345 categories
max_moves: 150            # the agent's moves per redraw (Table 2: total_strokes)
# Planning at decision time (docs/evaluation.md): 1 draws greedily (argmax Q); K > 1 makes each move the
# best of the agent's top K by its own rollouts to the end, a better drawing for K - 1 rollouts per move.
lookahead_candidates: 1
lookahead_moves: null     # with K > 1: null plans every move; N plans each redraw's first N moves only
guesses: 3                # categories returned per guess, most probable first
# The Q-network under bfloat16 autocast: faster for large batches on CPUs with AMX / AVX512-BF16,
# slower for a single drawing, and its argmax may differ from the fp32 agent's now and then.
bf16: false

# What a drawing may hold (POST /api/redraw, /api/classify, /api/execute); beyond, 413 or 422.
limits:
  max_body_bytes: 262144  # request body, bytes (413 beyond)
  max_strokes: 200        # strokes per drawing (the 345 development files: at most 185)
  max_points: 5000        # points over all strokes (simplified files: at most 723; the page sends its pointer path)
  max_abs_coordinate: 1.0e6   # |x|, |y| in the client's units

# Redraws and guesses are batched, each on a worker thread of its own: requests that arrive while the
# worker is busy, or in a burst, run together (a redraw batch is one SketchEnv episode, one Q-network
# forward pass per move for the whole batch; a guess batch is one classifier forward pass).
batching:
  redraw:
    max_batch: 32         # drawings per batched episode
    quiet_ms: 20          # a batch closes when no request has come for this long ...
    max_wait_ms: 200      # ... or this long after its first request
    max_pending: 128      # requests waiting; beyond, 503
  classify:               # a guess costs milliseconds: waiting long for company would cost more than it saves
    max_batch: 64
    quiet_ms: 2
    max_wait_ms: 20
    max_pending: 256

# Robot jobs (POST /api/execute): one at a time, each in its own process, running
# torchrl_sketch.execute.run on the agent's waypoints with conf/execute.yaml, robot=<robot>, arm=<arm> and overrides.
jobs:
  robot: sapien           # conf/robot/<robot>.yaml: sapien (simulated; video where a Vulkan device exists) | kinematic (IK only)
                          # | plotter (files for a pen plotter: plot.svg, plot.hpgl, plot.gcode; docs/plotter.md)
  arm: teo                # conf/arm/<arm>.yaml: teo | panda | xarm_lite6
  overrides: []           # more overrides of conf/execute.yaml, e.g. 'jobs.overrides=["robot.sim.camera_fps=5"]'
  max_jobs: 4             # jobs queued or running; beyond, 429
  timeout_s: 600          # a job running longer is stopped and reported failed
  keep: 100               # finished jobs remembered (their files stay in the run directory)

hydra:
  run:
    dir: outputs/serve/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
