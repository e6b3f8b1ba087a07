# @package _global_
# The paper's section V-B: start anywhere in the field, any heading and turning rate.
env:
  init: random               # uniform x, y in [0, 1000], theta in [-pi, pi), |theta_dot| <= pi/12
