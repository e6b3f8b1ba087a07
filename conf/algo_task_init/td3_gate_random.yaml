# @package _global_
# TD3 on the paper's gate from random starts (loaded by config.yaml's
# `optional algo_task_init: ${algo}_${task}_${init}`; the command line still wins).
# n-step returns: over seeds 0-9 (two jobs at a time, 2026-12-24), 5-step returns validated
# better than one step on both halves (mean best validation 0.9704 against 0.9692 on seeds
# 0-4, 0.9700 against 0.9684 on seeds 5-9; lowest 0.970 against 0.968 and 0.964), and every
# seed reached 97% validation, so the early stop ends the run sooner (docs/training.md,
# "n-step returns"; chosen on validation, the test read after).
# Reward: the paper's (conf/config.yaml). The progress reward, seeds 0-4 (2026-12-25),
# validated as the paper's seed for seed (0.9712) and passed fewer held-out starts (0.9690
# against 0.9701; docs/training.md, "The progress reward for TD3 and SAC").
collector:
  n_steps: 5                 # 5-step returns (conf/config.yaml, collector.n_steps)
# With 5-step returns every seed reaches 97% validation early (30,720-102,400 frames), and
# the early stop at the first 97% ended the runs there. Trained to the whole budget, the same
# runs found better validated policies: over seeds 0-9 mean best validation 0.9720 against
# 0.9702 (0.9712 against 0.9704 on seeds 0-4, 0.9728 against 0.9700 on seeds 5-9), lowest
# 0.970 on both (docs/training.md, "The early stop with 5-step returns").
trainer:
  early_stop:
    target_success: null     # train all collector.total_frames (163840), keep the best validated policy
