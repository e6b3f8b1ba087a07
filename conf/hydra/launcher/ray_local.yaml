# Ray through Hydra's Ray launcher (pip install "shiprl[ray]"): a Ray of its own on this
# machine on 127.0.0.1, started for the sweep and shut down when it ends. Each job is
# one Ray task reserving one CPU per torch thread, so jobs run CPUs / threads at a time:
#   python -m shiprl -m hydra/launcher=ray_local algo=naf,td3 seed=0,1,2,3,4
# For a running Ray cluster use hydra/launcher=ray_cluster (conf/hydra/launcher/ray_cluster.yaml).
# hydra_plugins/shiprl_plugins/ray_local_launcher.py: Ray's single-machine mode, node 127.0.0.1.
defaults:
  - ray                      # hydra_ray_launcher's config: ray.init -> ray.init(), ray.remote -> ray.remote()
  - _self_

_target_: hydra_plugins.shiprl_plugins.ray_local_launcher.LocalRayLauncher  # Hydra's Ray launcher on the loopback address

ray:
  init:                      # keyword arguments of ray.init()
    address: local           # always start a new local Ray (never join one found via RAY_ADDRESS)
    _node_ip_address: 127.0.0.1  # the node's address: the loopback (kept by the single-machine mode)
    include_dashboard: false # no dashboard web server
    num_cpus: null           # CPUs this Ray may use (null: all of this machine's)
  remote:                    # keyword arguments of ray.remote() for every job
    num_cpus: ${cpus_per_job:${threads}}  # CPUs reserved per job = torch threads per job (threads=auto: 1; Ray sets OMP_NUM_THREADS to it, which auto follows)
    max_retries: 0           # a failed job is not rerun (a training run is not idempotent)
