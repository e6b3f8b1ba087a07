# Ray through Hydra's Ray launcher (pip install "shiprl[ray]"), on a running Ray cluster.
# Every node needs the same Python environment with shiprl installed, and the sweep folder on a
# file system shared with the driver (jobs write their run folders where they run):
#   RAY_ADDRESS=ray://<head>:10001 python -m shiprl -m hydra/launcher=ray_cluster seed=0,1,2,3,4
# or, on a node of the cluster (started with `ray start`), leave RAY_ADDRESS unset ("auto").
defaults:
  - ray                      # hydra_ray_launcher's config: ray.init -> ray.init(), ray.remote -> ray.remote()
  - _self_

ray:
  init:                      # keyword arguments of ray.init()
    address: ${oc.env:RAY_ADDRESS,auto}  # ray://<head>:10001 (Ray Client), <head>:6379, or auto: the cluster of this node
  remote:                    # keyword arguments of ray.remote() for every job
    num_cpus: ${cpus_per_job:${threads}}  # CPUs reserved per job = torch threads per job (threads=auto: 1; Ray sets OMP_NUM_THREADS to it, which auto follows)
    max_retries: 0           # a failed job is not rerun (a training run is not idempotent)
