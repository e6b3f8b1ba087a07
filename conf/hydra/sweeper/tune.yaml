# Hyperparameter search with Hydra's Optuna sweeper (pip install "shiprl[tune]");
# hydra_plugins/shiprl_plugins/tune_sweeper.py.
# Searches the settings that decide how soon a controller is good: the learner's learning
# rates, the update ratio, the batch size and the number of ships. Each trial is one training
# run (its folder: hydra.sweep.dir/<trial>); it maximises shiprl.training.objective (validation only).
#   python -m shiprl -m hydra/sweeper=tune algo=naf hydra.sweep.dir=outputs/tune/naf
# The same command again continues the search in that folder (SQLite storage).
defaults:
  - optuna                   # hydra_optuna_sweeper's config (OptunaSweeperConf)
  - override sampler: tpe    # Optuna's TPE sampler (hydra/sweeper/sampler: tpe | random | cmaes | grid ...)
  - _self_

_target_: hydra_plugins.shiprl_plugins.tune_sweeper.TuneSweeper  # Optuna's sweeper, continuing a stored study
direction: maximize          # the objective: 1 + 1 / (1 + minutes to 97% validation), or the best validation success below it
study_name: shiprl           # the study's name in the storage
storage: sqlite:///${hydra.sweep.dir}/optuna.db  # persistent study in the sweep folder (a killed search continues)
n_trials: 30                 # trials completed in all, over continued searches too
n_jobs: 1                    # trials launched at once (with hydra/launcher=joblib and n_jobs=2: two in parallel)
max_failure_rate: 0.0        # fraction of failed trials in a batch that stops the search
custom_search_space: hydra_plugins.shiprl_plugins.tune_sweeper.learning_rates  # every algo.*lr, log-uniform within 10x of its value
sampler:
  seed: 0                    # seed of the sampler (a repeated search suggests the same trials)
  n_startup_trials: 10       # random trials before TPE models the objective
params:                      # search space in Hydra's override syntax (choice, interval, range, tag(log, ...))
  trainer.updates_per_frame: choice(0.125, 0.25, 0.5, 1.0)  # optimisation steps per collected frame
  replay_buffer.batch_size: choice(64, 128, 256, 512)       # transitions per optimisation step
  env.num_ships: choice(4, 8, 16, 32, 64)                   # ships simulated at once (divides frames_per_batch 1024)
