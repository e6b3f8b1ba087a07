# @package _global_
# NAF on the paper's gate from random starts (loaded by config.yaml's
# `optional algo_task_init: ${algo}_${task}_${init}`; the command line still wins).
# With the paper's reward, equation (2), a ship circling in place earns about 0.75 a step for
# ever, against about 1 for one sailing at the gate. On one machine two of NAF's seeds 0-4
# collapsed (seed 0 into circling: validation 0.0, 94% timeouts) and kept best validations
# of 0.86 and 0.898. The progress reward pays the distance gained to the gate, so circling
# earns nothing: the same seeds validated at 0.964-0.974, none collapsing, on a shorter
# path than the pursuit's (docs/results.md, "Choosing the defaults", "The progress reward").
env:
  reward:
    kind: progress           # distance gained to the gate's nearest point, in full-speed steps (conf/config.yaml, env.reward)
# The budget: over the same five seeds (this release's defaults, 163840 frames) the best
# validated policy was found at 51,200-153,600 frames, and none validated better after
# 143,360: stopped there, every seed keeps a policy of the same validation success (four the
# same policy; seed 4 its 143,360-frame one, 0.972 as its 153,600-frame one), read off their
# evaluations.csv (a seeded run is the same run until it stops). 20,480 fewer frames, about
# 8% of a `make train` (docs/results.md, "Choosing the defaults", "The training budget").
collector:
  total_frames: 143360       # most frames to train (140 batches; config.yaml's 163840 elsewhere)
