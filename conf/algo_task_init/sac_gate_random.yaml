# @package _global_
# SAC on the paper's gate from random starts (loaded by config.yaml's
# `optional algo_task_init: ${algo}_${task}_${init}`; the command line still wins).
# n-step returns: over seeds 0-9 (two jobs at a time, 2026-12-24), 5-step returns validated
# better than one step on both halves (mean best validation 0.9684 against 0.9672 on seeds
# 0-4, 0.9672 against 0.9652 on seeds 5-9; lowest 0.966 against 0.962 and 0.962 against
# 0.954), and on 2000 held-out starts too (docs/training.md, "n-step returns"; chosen on
# validation, the held-out and test starts read after).
# Reward: the paper's (conf/config.yaml). The progress reward, seeds 0-4 (2026-12-25),
# validated 0.9688 against 0.9684 and passed fewer held-out starts (0.9661 against 0.9671;
# docs/training.md, "The progress reward for TD3 and SAC").
collector:
  n_steps: 5                 # 5-step returns (conf/config.yaml, collector.n_steps)
