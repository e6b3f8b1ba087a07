# @package _global_
# NAF on random courses (loaded by config.yaml's `optional algo_task: ${algo}_${task}`): the
# slalom's bound, with which seeds 0-4 validated at 0.970-0.974 on the progress reward
# (docs/tasks.md); unbounded, NAF's tanh saturated for good on two of three
# slalom seeds.
algo:
  mu_bound: 3.0              # |pre-tanh mu| beyond this is penalised (conf/algo/naf.yaml)
