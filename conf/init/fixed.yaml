# @package _global_
# The paper's section V-A: every episode starts at (50 m, 50 m), heading east, not turning.
env:
  init: fixed                # start state: (50, 50, pi/2, 0)
