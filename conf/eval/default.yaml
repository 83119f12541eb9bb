# Which test sketches Table 3 and Fig. 5 are computed on.
defaults:
  - schema    # types and allowed values: torchrl_sketch/config.py
  - _self_

categories: null     # null: data.train_categories + data.test_categories (the paper's 13); all: every category file; or [names]
per_category: 20     # the first N drawings of each category's test split (key_id hash split)
figures: true        # one Fig. 5 PNG per sketch; overview.png (first sketch per category) is always drawn
lookahead_candidates: 1  # 1: the greedy agent (argmax Q); K > 1: each move the best of its top K by rollouts to the end
lookahead_moves: null    # with K > 1: null plans every move; N plans each episode's first N moves only (most of the gain, a fraction of the cost)
