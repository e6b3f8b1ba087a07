# @package _global_
# TD3 on the paper's gate from random starts (loaded by config.yaml's
# `optional algo_task_init: ${algo}_${task}_${init}`; the command line still wins).
# n-step returns: over seeds 0-9 (two jobs at a time, 2026-12-24), 5-step returns validated
# better than one step on both halves (mean best validation 0.9704 against 0.9692 on seeds
# 0-4, 0.9700 against 0.9684 on seeds 5-9; lowest 0.970 against 0.968 and 0.964), and every
# seed reached 97% validation, so the early stop ends the run sooner (docs/training.md,
# "n-step returns"; chosen on validation, the test read after).
collector:
  n_steps: 5                 # 5-step returns (conf/config.yaml, collector.n_steps)
