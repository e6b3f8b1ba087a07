# @package _global_
# DDPG on the paper's gate from random starts (loaded by config.yaml's
# `optional algo_task_init: ${algo}_${task}_${init}`; the command line still wins).
# Side by side on one machine, seeds 0-3 (two jobs at a time), the paper's reward kept best
# validations of 0.918, 0.968, 0.914 and 0.942 and the progress reward 0.970, 0.968, 0.966
# and 0.972 (seed 4, run after: 0.966 and 0.970), every seed at least as good: with
# equation (2) the paper's reward pays a ship circling near the gate about 0.75 a step, the
# progress reward nothing (docs/results.md, "Choosing the defaults", "The progress reward").
env:
  reward:
    kind: progress           # distance gained to the gate's nearest point, in full-speed steps (conf/config.yaml, env.reward)
# n-step returns: over seeds 0-9 (two jobs at a time, 2026-12-24), 5-step returns validated
# better than one step on both halves (mean best validation 0.9700 against 0.9684 on seeds
# 0-4, 0.9712 against 0.9696 on seeds 5-9; lowest 0.970 against 0.966 on each), and every
# seed reached 97% validation, so the early stop ends the run sooner (docs/training.md,
# "n-step returns"; chosen on validation, the test read after).
collector:
  n_steps: 5                 # 5-step returns (conf/config.yaml, collector.n_steps)
# With 5-step returns every seed reaches 97% validation early (20,480-153,600 frames), and the
# early stop at the first 97% ended the runs there. Trained to the whole budget instead, the
# same runs (a seeded run is the same run until it stops) found better validated policies:
# mean best validation 0.9720 against 0.9700 on seeds 0-4 and at least 0.9728 against 0.9712
# on seeds 5-9, lowest 0.970 on both (docs/training.md, "The early stop with 5-step returns").
trainer:
  early_stop:
    target_success: null     # train all collector.total_frames (163840), keep the best validated policy
