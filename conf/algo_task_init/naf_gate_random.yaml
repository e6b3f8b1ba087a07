# @package _global_
# NAF on the paper's gate from random starts (loaded by config.yaml's
# `optional algo_task_init: ${algo}_${task}_${init}`; the command line still wins).
# With the paper's reward, equation (2), a ship circling in place earns about 0.75 a step for
# ever, against about 1 for one sailing at the gate. On one machine two of NAF's seeds 0-4
# collapsed (seed 0 into circling: validation 0.0, 94% timeouts) and kept best validations
# of 0.86 and 0.898. The progress reward pays the distance gained to the gate, so circling
# earns nothing: the same seeds validated at 0.964-0.974, none collapsing, on a shorter
# path than the pursuit's (README, "Choosing the defaults", "The progress reward").
env:
  reward:
    kind: progress           # distance gained to the gate's nearest point, in full-speed steps (conf/config.yaml, env.reward)
