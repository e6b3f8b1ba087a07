# @package _global_
# NAF from the fixed start (loaded by config.yaml's `optional algo_init: ${algo}_${init}`):
# with 8 ships seeds 0-9 all passed, with config.yaml's 16 seeds 1, 3 and 5 never did in
# 102,400 frames (docs/results.md, "Why NAF simulates 8 ships from the fixed start"). DDPG,
# TD3 and SAC pass 5 of 5 with 16 and keep it (TD3 and SAC lost a seed with 8).
env:
  num_ships: 8               # ships simulated at once from the one start (frames_per_batch stays 1024)
exploration:
  annealing_frames: 800000   # 100000 steps of the 8 ships, the schedule its results were measured with (docs/training.md, "The exploration schedule")
