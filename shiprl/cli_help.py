"""``--help`` of the Hydra entry points (``python -m shiprl``, ``python -m shiprl.evaluate``).

Hydra's own ``--help`` lists the options of every config group its search path holds. With
TorchRL's structured configs registered (``shiprl.configs``: some 190 groups) it builds the
config repository once per group, each a deep copy of the whole ConfigStore, which took 50 to
100 s on a two-core machine (hydra-ecosystem/hydra#1543; hydra-zen#769). The help printed here
is the config's own ``hydra.help.template`` with ``$CONFIG`` the config composed with the given
overrides, as Hydra prints it, after one composition. ``--hydra-help`` is left to Hydra.
"""

from __future__ import annotations

import string
from collections.abc import Sequence

HELP_FLAGS = ("--help", "-h")


def wants_help(argv: Sequence[str]) -> bool:
    """Whether the command line asks for the application's help."""
    return any(arg in HELP_FLAGS for arg in argv)


def help_text(config_name: str, argv: Sequence[str]) -> str:
    """The help of ``config_name`` (a config of ``shiprl.conf``), composed with the overrides
    of ``argv`` (its flags are ignored)."""
    from omegaconf import OmegaConf, open_dict

    from shiprl.configs import compose_config

    overrides = [arg for arg in argv if not arg.startswith("-")]
    cfg = compose_config(overrides, config_name, return_hydra_config=True)
    template = str(cfg.hydra.help.template)
    with open_dict(cfg):
        del cfg["hydra"]
    return string.Template(template).safe_substitute(CONFIG=OmegaConf.to_yaml(cfg))


def print_help_or_exit(prog: str, config_name: str, argv: Sequence[str]) -> None:
    """Print the help; a bad override (an unknown option or key) exits with one line."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    try:
        print(help_text(config_name, argv))
    except (HydraException, OmegaConfBaseException) as err:
        raise SystemExit(f"{prog}: {err}") from None
