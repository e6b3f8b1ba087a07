# @package _global_
# The paper's task: one gate, (850, 900)-(950, 900), no current; the observation is the
# state [x, y, theta, theta_dot].
env:
  current:
    max_speed: 0.0           # no current
  course:
    name: paper              # the single gate of env.params
