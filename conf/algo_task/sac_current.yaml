# @package _global_
# SAC under a current (loaded by config.yaml's `optional algo_task: ${algo}_${task}`).
# Over seeds 0-4 every run found its best validated policy at 61,440-81,920 frames and none
# improved after three validations without improvement; read off their evaluations.csv,
# patience 3 keeps the same selected policies after 543-945 s instead of 874-1541 s, and
# seed 4 rerun with it wrote the same rows and policy in 540 s against 882 s (docs/tasks.md). On the gate from random starts SAC keeps no patience: its seed 4
# there found its best after four validations without improvement.
trainer:
  early_stop:
    patience: 3              # stop after 3 validations without a better policy (the 97% target stays too)
