# @package _global_
# NAF from random starts (loaded by config.yaml's `optional algo_init: ${algo}_${init}`).
# Over seeds 0-4, the early stop at the first 97% validation kept policies of best validation
# success 0.970 mean (0.968 lowest); training the whole budget kept 0.971 mean (0.968): the
# early stop made it a little worse, so NAF trains all its frames and exports the best
# validated policy (docs/results.md, "Choosing the defaults"). The other learners keep config.yaml's
# early stop (not measured this way). Measured on task=gate; it applies under every task from
# random starts (no NAF run under task=current reached 97% anyway; slalom already trains all).
trainer:
  early_stop:
    target_success: null     # train all collector.total_frames (163840; 143360 on the gate: conf/algo_task_init/naf_gate_random.yaml), keep the best validated policy
