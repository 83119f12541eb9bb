# Quick, Draw! sketches (Section 5 of the paper; train dataset size from Table 2).
# null: $QUICKDRAW_ROOT if set, else <repo root>/../shared/data/quickdraw (torchrl_sketch.data.default_data_root).
# Either <root>/simplified/<category>.ndjson or <root>/<category>.ndjson (official download layout).
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

root: null
train_categories: [book, hammer, chair, fan, mountain, flower, bus, whale]
test_categories: [wine bottle, dog, triangle, sun, The Mona Lisa]
# Fractions of every category held out for testing and for validation, chosen by a SHA-256 hash of
# key_id at opposite ends of the hash range (torchrl_sketch/data/splits.py): ~20 test and ~20 validation
# sketches per category in the 400-per-category development subset, thousands with the full files.
# Everything decided while training (periodic evaluations, the best checkpoint, ablations) reads the
# validation split; Table 3 reads the test split once.
test_fraction: 0.05
val_fraction: 0.05
# Train dataset size, balanced over the train categories (a category that runs short is filled up by
# the others). Table 2 gives 3000; with 5% + 5% held out, the 400-per-category development subset holds
# 2872 train drawings of the 8 train categories, so 2800 here (data.train_size=3000 with the full files).
train_size: 2800
# Picks which train-split drawings form the train set.
seed: 0
# Drawings read per category for evaluation (null: the whole file).
limit_per_category: null
canvas_size: 84
margin: 4
