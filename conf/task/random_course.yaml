# @package _global_
# A course of 3 gates of 100 m drawn per episode (centres uniform in [150, 850]^2, at least
# 250 m apart in turn, any orientation), no current.
env:
  current:
    max_speed: 0.0           # no current
  course:
    name: random             # drawn per episode from the environment's generator
    num_gates: 3             # gates per course
