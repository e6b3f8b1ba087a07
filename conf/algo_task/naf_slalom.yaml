# @package _global_
# NAF on the slalom (loaded by config.yaml's `optional algo_task: ${algo}_${task}`): two of
# three seeds saturated mu's tanh for good without the bound (0% validation throughout);
# with it both reached 97% validation (docs/tasks.md).
algo:
  mu_bound: 3.0              # |pre-tanh mu| beyond this is penalised (conf/algo/naf.yaml)
