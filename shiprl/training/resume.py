"""``python -m shiprl.resume RUN_DIR [key=value ...]``: continue a run from its checkpoint.

The run's own composed config (``RUN_DIR/.hydra/config.yaml``) is reloaded, the given
overrides are applied (typically a longer ``collector.total_frames``), and training continues
from the newest checkpoint in ``RUN_DIR/checkpoints/``, appending to the same metrics files:
the frame count, the episode numbering and the evaluation rows carry on where the checkpoint
left them (rows written after it, by a run that was killed, are cut back first).

Only keys that do not change what was learned so far may be overridden: the training length,
the evaluation and trainer schedules, threads, the device (a run trained on a GPU may
continue on the CPU) and the logger's options. A run that stopped early is judged again by
the resumed config's ``trainer.early_stop``: with a higher target or a longer patience (or
none) it goes on as a run with those settings from the start would have.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from omegaconf import OmegaConf

from shiprl.configs import ShipRLConfig
from shiprl.validation import ConfigError, validate_config

RESUMABLE_PREFIXES = ("collector.total_frames", "trainer.", "eval.", "threads", "device",
                      "logger.")

log = logging.getLogger("shiprl")
_ABSENT = object()


def load_run_config(run_dir: Path, overrides: list[str]):
    config_file = run_dir / ".hydra" / "config.yaml"
    if not config_file.is_file():
        raise FileNotFoundError(f"{config_file} not found: {run_dir} is not a shiprl run folder")
    saved = OmegaConf.load(config_file)
    saved.pop("hydra", None)
    for item in overrides:
        key = item.split("=", 1)[0]
        if "=" not in item or not key.startswith(RESUMABLE_PREFIXES):
            raise ConfigError(
                f"override {item!r} is invalid for a resume: expected key=value with a key "
                f"starting with one of {RESUMABLE_PREFIXES}"
            )
    schema = OmegaConf.structured(ShipRLConfig)
    cfg = OmegaConf.merge(schema, saved, OmegaConf.from_dotlist(overrides))
    floor = "trainer.early_stop.patience_from_success"
    if (OmegaConf.select(saved, floor, default=_ABSENT) is _ABSENT
            and not any(item.startswith(floor + "=") for item in overrides)):
        # a run written before the patience had a floor counted it from the first validation
        OmegaConf.update(cfg, floor, None)
    average = "trainer.policy_average"
    asked, own = OmegaConf.select(cfg, average), OmegaConf.select(saved, average, default=0.0)
    if asked != own:
        raise ConfigError(f"{average}={asked} is invalid for a resume: expected the run's own "
                          f"{own} (an average of the weights already trained cannot be made "
                          "afresh)")
    return cfg


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m shiprl.resume", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a run folder written by python -m shiprl")
    parser.add_argument("overrides", nargs="*", help="key=value, e.g. collector.total_frames=N")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s] %(message)s")
    from shiprl.training.trainer import resumable_checkpoint, run

    # Every refusal comes before anything in the run folder is touched.
    try:
        cfg = load_run_config(args.run_dir, args.overrides)
        validate_config(cfg)
        resumable_checkpoint(cfg, args.run_dir)
    except (ConfigError, FileNotFoundError) as err:
        raise SystemExit(f"shiprl.resume: {err}") from None
    OmegaConf.save(cfg, args.run_dir / ".hydra" / "config.yaml")
    summary = run(cfg, args.run_dir, resume=True)
    log.info("resumed run finished at %d frames: success %.1f%%", summary["frames"],
             100 * summary["success_rate"])
    return summary

