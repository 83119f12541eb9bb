# Quick, Draw! sketches (Section 5 of the paper; train dataset size from Table 2).
# null: $QUICKDRAW_ROOT if set, else <repo root>/../shared/data/quickdraw (torchrl_sketch.data.default_data_root).
# Either <root>/simplified/<category>.ndjson or <root>/<category>.ndjson (official download layout).
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

root: null
train_categories: [book, hammer, chair, fan, mountain, flower, bus, whale]
test_categories: [wine bottle, dog, triangle, sun, The Mona Lisa]
# Fraction of each train category held out for testing, chosen by a SHA-256 hash of key_id.
# 5% keeps Table 2's 3000 train sketches within the 400-per-category development subset
# (~20 test sketches per train category there; thousands with the full files).
test_fraction: 0.05
# Table 2's train dataset size, balanced over the train categories (a category that runs short
# is filled up by the others).
train_size: 3000
# Picks which train-split drawings form the train set.
seed: 0
# Drawings read per category for evaluation (null: the whole file).
limit_per_category: null
canvas_size: 84
margin: 4
