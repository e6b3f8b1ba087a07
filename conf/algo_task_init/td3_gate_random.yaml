# @package _global_
# TD3 on the paper's gate from random starts (loaded by config.yaml's
# `optional algo_task_init: ${algo}_${task}_${init}`; the command line still wins).
# n-step returns: over seeds 0-4, 5-step returns validated better than one step for every
# learner (mean best validation +0.12 to +0.16 points, the lowest seed no worse), every seed
# of DDPG, TD3 and NAF reaching 97% validation (docs/training.md, "n-step returns"; chosen on
# validation, the test read after).
collector:
  n_steps: 5                 # 5-step returns (conf/config.yaml, collector.n_steps)
