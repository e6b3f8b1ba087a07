"""shiprl's Hydra plugins: the SLURM launcher (``hydra/launcher=slurm``) and the tuning
sweeper (``hydra/sweeper=tune``).

Hydra instantiates launchers and sweepers only from the ``hydra_plugins`` namespace package,
and imports every module in it at start-up, so these modules import nothing of shiprl (no
torch) and define their plugin only where its optional extra is installed.
"""
