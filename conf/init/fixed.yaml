# @package _global_
# The paper's section V-A: every episode starts at (50 m, 50 m), heading east, not turning.
env:
  init: fixed                # start state: (50, 50, pi/2, 0)
collector:
  total_frames: 102400       # one start to master: at most 100 batches
eval:
  every_frames: 10240        # the validation from the fixed start is one cheap episode
trainer:
  early_stop:
    target_success: 1.0      # the one start passes: nothing left to select for
