# SLURM through Hydra's submitit launcher (pip install "shiprl[slurm]");
# hydra_plugins/shiprl_plugins/slurm_launcher.py.
# Each job of a sweep is one SLURM task of a job array, with one CPU per torch thread and a
# time limit computed from its training length. The keys after overhead_min are submitit's
# (hydra_submitit_launcher's SlurmQueueConf, sbatch's options):
#   python -m shiprl -m hydra/launcher=slurm hydra.launcher.partition=<partition> seed=0,1,2
_target_: hydra_plugins.shiprl_plugins.slurm_launcher.SlurmLauncher
timeout_min: null            # time limit per job, minutes; null = ceil(total_frames * updates_per_frame / updates_per_second / 60 + overhead_min) of the sweep's longest job
updates_per_second: 25       # optimisation steps per second assumed for the limit (half SAC's ~50/s, the slowest learner, on one shared core)
overhead_min: 10             # minutes added to the limit for start-up, validations, the final test and figures
submitit_folder: ${hydra.sweep.dir}/.submitit/%j  # submitit's job scripts, pickles and logs (%j: the SLURM job id)
cpus_per_task: ${cpus_per_job:${threads}}  # CPUs per task = torch threads per job (threads=auto: 1, and the job then trains on the CPUs it was given)
gpus_per_node: null          # shiprl trains on the CPU: no GPU
tasks_per_node: 1            # one task per job: a job is one training run
mem_gb: 2                    # memory per job, GB (a default run peaks at about 0.6 GB)
nodes: 1                     # nodes per job
name: shiprl                 # SLURM job name (shown by squeue)
stderr_to_stdout: false      # keep stderr in its own log file
partition: null              # SLURM partition (sbatch --partition); null = the cluster's default
qos: null                    # quality of service (sbatch --qos)
comment: null                # job comment (sbatch --comment)
constraint: null             # node features required (sbatch --constraint)
exclude: null                # nodes to avoid (sbatch --exclude)
gres: null                   # generic resources (sbatch --gres)
cpus_per_gpu: null           # (sbatch --cpus-per-gpu); unused without GPUs
gpus_per_task: null          # (sbatch --gpus-per-task); unused without GPUs
mem_per_gpu: null            # (sbatch --mem-per-gpu); unused without GPUs
mem_per_cpu: null            # memory per CPU instead of mem_gb (sbatch --mem-per-cpu), e.g. 2G
account: null                # account charged (sbatch --account)
signal_delay_s: 120          # seconds before the limit at which SLURM signals the job (USR2)
max_num_timeout: 0           # resubmissions after a timeout; 0: continue a timed-out run with python -m shiprl.resume RUN_DIR
additional_parameters: {}    # other sbatch options, e.g. {mail-type: END, mail-user: me@example.org}
array_parallelism: 256       # most jobs of the array running at once
setup: null                  # shell lines run before the job, e.g. ["module load python/3.11", "source .venv/bin/activate"]
