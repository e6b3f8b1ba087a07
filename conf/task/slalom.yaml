# @package _global_
# The slalom: (300, 150)-(300, 250), then (500, 600)-(600, 600), then (850, 900)-(950, 900),
# passed in order, no current; the observation gains the target gate's ends and the next's.
env:
  current:
    max_speed: 0.0           # no current
  course:
    name: slalom             # the three gates above
