# Evaluation of a controller on a set of start states: python -m shiprl.evaluate key=value ...

# The controller: a run folder (its policy.pt, with the task of its .hydra/config.yaml), a
# policy.pt file (TorchScript: raw observation [..., D] -> turning rate [..., 1] in rad/s;
# D = 4, the state, in the paper's task), or a baseline: baseline:pursuit,
# baseline:cog_pursuit (steers the ground track: compensates a current) or baseline:random.
# Required. A policy whose recorded observation layout does not match the task is refused.
policy: ???
# The start states: fixed (the paper's (50, 50, pi/2, 0), one episode; the stochastic random
# controller runs num_starts episodes from it), random (num_starts states, uniform over the
# field, heading and turning rate, drawn with start_seed), or the path of a CSV file of
# x,y,theta,theta_dot rows in SI units (a header is optional; with a current the rows may
# add current_x,current_y in m/s, else the currents are drawn with start_seed).
starts: random
# How many random start states (an integer >= 1).
num_starts: 1000
# Seed of the random start states; the same seed gives the same starts for every controller.
start_seed: 12345
# Seed of the random controller's own generator.
seed: 0
# Time limit in steps per gate (an integer >= 1); null keeps the run's (default 5000 = 1000 s).
max_steps: null
# The task's current: its maximum speed in m/s (0 = none); null keeps the run's (a baseline
# or a lone policy file: the paper's task). Random starts draw their currents with start_seed.
current_max_speed: null
# The task's course: paper, slalom or random (3 random gates, drawn with start_seed); null
# keeps the run's.
course: null
# Also evaluate baseline:pursuit and baseline:random on the same starts (learned policies only).
compare_baselines: true
# Where evaluation_<controller>.csv and evaluation.json are written; Hydra's run folder by
# default.
output_dir: ${hydra:runtime.output_dir}

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
  help:
    app_name: shiprl.evaluate
    template: |-
      shiprl.evaluate: a controller (a run folder, a policy.pt or a baseline) on a set of start states.

      Usage: python -m shiprl.evaluate policy=RUN_DIR|POLICY.pt|baseline:NAME [key=value ...]
             python -m shiprl.evaluate policy=RUN_DIR                    (the 1000 test starts, seed 12345)
             python -m shiprl.evaluate policy=RUN_DIR starts=STARTS.csv  (x,y,theta,theta_dot rows)
             python -m shiprl.evaluate policy=baseline:cog_pursuit current_max_speed=2

      Writes evaluation_<controller>.csv (one row per episode) and evaluation.json to
      output_dir and prints a table. Each key is explained in conf/evaluate.yaml.

      == Config ==
      Override anything in the config (key=value)

      $CONFIG
