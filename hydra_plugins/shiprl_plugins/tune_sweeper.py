"""Hyperparameter search with Hydra's Optuna sweeper: ``hydra/sweeper=tune``.

conf/hydra/sweeper/tune.yaml selects :class:`TuneSweeper`, Hydra's Optuna sweeper with two
additions:

- **A search continues.** The study lives in SQLite in the sweep folder. Started again with the
  same ``hydra.sweep.dir``, the search loads it, marks the trials a killed search left running
  as failed, numbers new job folders after the trials already there (folder ``n`` = trial
  ``n``), and runs until ``n_trials`` trials have completed in all. (So one search at a time
  per study: a second one running at once would see the first one's trials as killed.)
- **Learning rates for any learner** (:func:`learning_rates`): every ``*lr`` key of the
  chosen ``algo`` (NAF's ``lr``; DDPG's and TD3's ``actor_lr`` and ``critic_lr``; SAC's also
  ``alpha_lr``) is searched log-uniformly within :data:`LR_FACTOR` of its configured value.

Trials maximise :func:`shiprl.training.objective.objective` (the task's return value). Needs the
``tune`` extra: ``pip install "shiprl[tune]"`` (hydra-optuna-sweeper).
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

try:
    from hydra_plugins.hydra_optuna_sweeper.optuna_sweeper import OptunaSweeper
except ImportError:  # the tune extra is not installed: no sweeper (tune.yaml needs "optuna")
    OptunaSweeper = None

log = logging.getLogger(__name__)

LR_FACTOR = 10.0  # learning rates are searched in [value / LR_FACTOR, value * LR_FACTOR]


def learning_rates(cfg: DictConfig, trial) -> None:
    """Suggest every learning rate of ``cfg.algo`` (Optuna's ``custom_search_space`` hook)."""
    for key, value in cfg.algo.items():
        if str(key).endswith("lr"):
            trial.suggest_float(f"algo.{key}", value / LR_FACTOR, value * LR_FACTOR, log=True)


def continue_study(storage: str, study_name: str) -> tuple[int, int]:
    """Mark the trials left running in a stored study as failed; returns (trials, completed),
    (0, 0) for a new study."""
    import optuna
    from optuna.trial import TrialState

    try:
        study = optuna.load_study(study_name=study_name, storage=storage)
    except KeyError:  # no such study yet
        return 0, 0
    trials = study.get_trials(deepcopy=False)
    for trial in trials:
        if trial.state == TrialState.RUNNING:  # the search that ran it was killed
            if hasattr(study._storage, "set_trial_state_values"):  # optuna >= 3
                study._storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL)
            else:
                study._storage.set_trial_state(trial._trial_id, TrialState.FAIL)
    return len(trials), sum(t.state == TrialState.COMPLETE for t in trials)


if OptunaSweeper is not None:

    class TuneSweeper(OptunaSweeper):
        """Hydra's Optuna sweeper that continues the study found in its storage."""

        def sweep(self, arguments: list[str]) -> None:
            impl = self.sweeper
            Path(str(impl.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
            if impl.storage is not None and impl.study_name is not None:
                trials, complete = continue_study(impl.storage, impl.study_name)
                if trials:
                    impl.job_idx = trials  # folder n holds trial n
                    impl.n_trials = max(0, impl.n_trials - complete)
                    log.info("Continuing study %s: %d trials complete, %d to go, next folder "
                             "%d", impl.study_name, complete, impl.n_trials, trials)
            return super().sweep(arguments)
