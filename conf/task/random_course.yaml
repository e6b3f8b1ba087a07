# @package _global_
# A course of 3 gates of 100 m drawn per episode (centres uniform in [150, 850]^2, at least
# 250 m apart in turn, any orientation), no current.
env:
  current:
    max_speed: 0.0           # no current
  reward:
    kind: progress           # distance gained to the target gate's nearest point: NAF seeds 0-4 validated at 0.970-0.974 and TD3 seeds 0-4 at 0.970-0.972 with it, where one of two NAF seeds on the paper's reward sat at 0% (docs/tasks.md)
  course:
    name: random             # drawn per episode from the environment's generator
    num_gates: 3             # gates per course
trainer:
  early_stop:
    target_success: null     # train the whole budget: the recipe measured over five seeds of NAF and of TD3 (docs/tasks.md), as on the slalom
