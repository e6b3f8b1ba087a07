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
