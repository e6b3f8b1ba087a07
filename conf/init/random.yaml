# @package _global_
# The paper's section V-B: start anywhere in the field, any heading and turning rate.
env:
  init: random               # uniform x, y in [0, 1000], theta in [-pi, pi), |theta_dot| <= pi/12
  num_ships: 32              # chosen on validation (docs/results.md, "Choosing the defaults"): 4 of 4 seeds reached 97% in fewer frames and updates than with 16
exploration:
  annealing_frames: 3200000  # 100000 steps of the 32 ships, the schedule the results were measured with (docs/training.md, "The exploration schedule")
