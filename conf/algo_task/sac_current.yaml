# @package _global_
# SAC under a current (loaded by config.yaml's `optional algo_task: ${algo}_${task}`).
# Over seeds 0-4 every run found its best validated policy at 61,440-81,920 frames and none
# improved after three validations without improvement; read off their evaluations.csv,
# patience 3 keeps the same selected policies after 543-945 s instead of 874-1541 s, and
# seed 4 rerun with it wrote the same rows and policy in 540 s against 882 s (docs/tasks.md).
# The count starts once the best validation has reached trainer.early_stop.patience_from_success
# (0.9), as it did in all five runs. On the gate from random starts SAC keeps no patience: two
# of ten seeds improved after 3 and 6 validations without improvement (docs/results.md, "No
# patience for SAC on the gate, and the patience's floor"). All of this was measured at 0.25
# updates per frame; at today's 0.125 (below) seeds 0-4 and 8-9 trained their whole budget,
# seeds 6-7 stopped at the 97% target and seed 5 alone on its patience. Seeds 0-5 continued
# without patience (seeds 0-4 to 245,760 frames) exported the same policies (docs/tasks.md).
trainer:
  early_stop:
    patience: 3              # stop after 3 validations without a better policy (the 97% target stays too)
  # Half the default updates per frame: over seeds 0-9 SAC validated 0.42 points better
  # (0.9676 against 0.9634, lowest seed 0.958 against 0.954) and passed 0.27 points more of
  # 2000 held-out starts, with most of its late decline gone (docs/tasks.md).
  updates_per_frame: 0.125   # optimisation steps per collected frame (conf/config.yaml: 0.25)
