"""``python -m shiprl``: train a controller, configured by Hydra (conf/config.yaml).

    python -m shiprl algo=ddpg init=random          # one run -> outputs/<date>/<time>/
    python -m shiprl -m algo=ddpg,naf seed=0,1,2    # a sweep -> outputs/multirun/...
    python -m shiprl --help                         # config groups and options
    python -m shiprl --cfg job                      # print the composed config
"""

from __future__ import annotations

import logging
import shutil
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from omegaconf import DictConfig

import shiprl.configs  # noqa: F401  (registers the structured configs)
from shiprl.cli_help import print_help_or_exit, wants_help
from shiprl.training.objective import objective
from shiprl.validation import ConfigError, validate_config

log = logging.getLogger("shiprl")


def _remove_empty_run(run_dir: Path) -> None:
    """Remove a run folder that holds only what was written before the run was refused:
    Hydra's files and empty folders."""
    if not run_dir.is_dir():
        return
    leftovers = [p for p in run_dir.rglob("*")
                 if p.is_file() and ".hydra" not in p.parts and p.name != "__main__.log"]
    if not leftovers:
        shutil.rmtree(run_dir)


def _refuse(run_dir: Path, err: Exception) -> None:
    _remove_empty_run(run_dir)
    log.error("%s", err)
    raise SystemExit(f"shiprl: cannot start: {err}") from None


@hydra.main(version_base="1.3", config_path="pkg://shiprl.conf", config_name="config")
def train(cfg: DictConfig) -> float:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        validate_config(cfg)
    except ConfigError as err:
        _refuse(run_dir, err)
    from shiprl.training import trainer

    try:
        graph = trainer.prepare(cfg, run_dir)
    except (ConfigError, ImportError, InstantiationException) as err:
        # a bad value, or e.g. the logger's package is not installed; any other exception is
        # a bug and keeps its traceback and the run folder
        _refuse(run_dir, err)
    summary = trainer.train(cfg, run_dir, graph)
    log.info(
        "%s/%s seed %d: success %.1f%% on %s, %d training episodes, %d frames, %.0f s -> %s",
        cfg.algo.name, cfg.env.init, cfg.seed, 100 * summary["success_rate"],
        summary["eval_starts"], summary["episodes"], summary["frames"], summary["wall_time_s"],
        run_dir,
    )
    # what a sweeper (hydra/sweeper=tune) maximises: validation only, never the test starts
    return objective(summary)


def main() -> None:
    if wants_help(sys.argv[1:]):  # answered without Hydra's slow group listing (cli_help.py)
        print_help_or_exit("shiprl", "config", sys.argv[1:])
        return
    train()


if __name__ == "__main__":
    sys.exit(main())
