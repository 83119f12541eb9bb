# The board pose written in the arm's config (arm.board). Types: torchrl_sketch/config.py (BoardConfig).
defaults:
  - schema
  - _self_

placement: arm
centre: ${arm.board.centre}
normal: ${arm.board.normal}
up: ${arm.board.up}
size: ${arm.board.size}
thickness: ${arm.board.thickness}
search: null
