# Ray through Hydra's Ray launcher (pip install "shiprl[ray]"): a Ray of its own on this
# machine, bound to 127.0.0.1, started for the sweep and shut down when it ends. Each job is
# one Ray task reserving one CPU per torch thread, so jobs run CPUs / threads at a time:
#   python -m shiprl -m hydra/launcher=ray_local algo=naf,td3 seed=0,1,2,3,4
# For a running Ray cluster use hydra/launcher=ray_cluster (conf/hydra/launcher/ray_cluster.yaml).
defaults:
  - ray                      # hydra_ray_launcher's config: ray.init -> ray.init(), ray.remote -> ray.remote()
  - _self_

ray:
  init:                      # keyword arguments of ray.init()
    address: local           # always start a new local Ray (never join one found via RAY_ADDRESS)
    _node_ip_address: 127.0.0.1  # bind Ray's services to the loopback address
    include_dashboard: false # no dashboard web server
    num_cpus: null           # CPUs this Ray may use (null: all of this machine's)
  remote:                    # keyword arguments of ray.remote() for every job
    num_cpus: ${threads}     # CPUs reserved per job = torch threads per job, as with joblib's n_jobs x threads
    max_retries: 0           # a failed job is not rerun (a training run is not idempotent)
