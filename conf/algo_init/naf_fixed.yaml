# @package _global_
# NAF from the fixed start (loaded by config.yaml's `optional algo_init: ${algo}_${init}`):
# with 16 ships, seeds 1 and 3 of 0-4 never passed in 102,400 frames; with 8, seeds 0-4 passed
# (README, Results). The other learners pass 5 of 5 with config.yaml's 16 and keep it.
env:
  num_ships: 8               # ships simulated at once from the one start (frames_per_batch stays 1024)
