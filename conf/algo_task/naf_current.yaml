# @package _global_
# NAF under a current (loaded by config.yaml's `optional algo_task: ${algo}_${task}`):
# one seed in five saturated mu's tanh for good without the bound (docs/tasks.md); with it, judged on validation, every seed of five learned.
algo:
  mu_bound: 3.0              # |pre-tanh mu| beyond this is penalised (conf/algo/naf.yaml)
