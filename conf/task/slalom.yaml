# @package _global_
# The slalom: (300, 150)-(300, 250), then (500, 600)-(600, 600), then (850, 900)-(950, 900),
# passed in order, no current; the observation gains the target gate's ends and the next's.
env:
  current:
    max_speed: 0.0           # no current
  reward:
    kind: progress           # distance gained to the target gate's nearest point: NAF seeds 0-2 took 0.970-0.998x the pursuit's steps on the validation starts both pass, against 1.063x (paper's reward) and 1.023-1.125x (span) (docs/tasks.md)
  course:
    name: slalom             # the three gates above
trainer:
  early_stop:
    target_success: null     # train the whole budget: after the first 97% validation the steps kept falling (docs/tasks.md)
