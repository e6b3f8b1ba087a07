# shiprl training configuration. Typed by shiprl/configs.py (ShipRLConfig); every value can
# be overridden on the command line, e.g. `python -m shiprl algo=naf init=fixed seed=3`.
# Order matters: this file's values override the optimizer and logger groups, and the algo
# and init groups override this file (e.g. init=fixed sets a shorter training).
defaults:
  - shiprl_schema            # the typed schema: unknown keys and wrong types fail at start-up
  - optimizer: adam          # TorchRL's registered optimizer config (torch.optim.Adam)
  - logger: csv              # TorchRL logger: csv | tensorboard | wandb | ... (if installed)
  - _self_
  - task: gate               # what to steer: gate | current | slalom | random_course  (conf/task/*.yaml)
  - algo: naf                # learner: naf | ddpg | td3 | sac  (conf/algo/*.yaml); NAF is the fastest to a good controller (README, Results)
  - init: random             # start states: fixed | random  (conf/init/*.yaml)
  - optional algo_task: ${algo}_${task}   # a learner's settings for one task, where measured (conf/algo_task/)
  - optional algo_init: ${algo}_${init}   # a learner's settings for one kind of start, where measured (conf/algo_init/)
  - optional algo_task_init: ${algo}_${task}_${init}   # a learner's settings for one task and kind of start, where measured (conf/algo_task_init/)

seed: 0                      # seeds torch, the environment's start states and the OU noise
threads: 1                   # torch intra-op threads: an integer >= 1 | auto = this process's cores / the joblib sweep's n_jobs, at most OMP_NUM_THREADS (shiprl/training/threads.py); 1 measured as fast as auto for make train alone (docs/training.md, "Threads")
device: auto                 # auto (CUDA when torch sees one, else the CPU) | cpu | cuda | cuda:N: env, networks, replay storage, collector, validation

env:
  init: random               # start states; set by the init group (conf/init/)
  num_ships: 16              # ships simulated in one batched environment
  num_envs: 1                # batched environments stepped in series (SerialEnv when > 1)
  compile: false             # torch.compile the env step's dynamics (pays off at large num_ships; docs/speed.md)
  edge_starts:               # training only: a share of the random starts drawn near a wall, heading out (shiprl.envs.ship_env.sample_edge_starts)
    fraction: 0.0            # chance that a random training start is such an edge start (0: the paper's uniform starts exactly)
    width: 40.0              # m: how far from the wall edge starts lie
  params:                    # the paper's Table I, SI units
    time_constant: 5.0       # T, s: turning-rate time constant
    speed: 3.0               # V, m/s: constant forward speed
    dt: 0.2                  # D, s: sampling interval, one Euler step per env step
    field_size: 1000.0       # the field is [0, field_size]^2 m; leaving it fails the episode
    gate_start: [850.0, 900.0]  # one end of the gate segment (x, y), m
    gate_end: [950.0, 900.0]    # the other end of the gate segment, m
    max_rate: 0.2617993877991494  # bound on the desired turning rate |r|, rad/s (15 deg/s)
    max_steps: 5000          # time limit in steps per gate of the course (a truncation, values bootstrap)
  reward:
    kind: paper              # "paper": exp(-(angle/pi)^2) per step, angle of the heading to the gate; "track": of the ground track (differs under a current); "span": 0 anywhere between the gate's ends; "progress": distance gained to the gate, in full-speed steps; "time": -1 per step
    success_bonus: 100.0     # added when a (course's) gate is passed; 1/(1-gamma) beats circling forever
    failure_penalty: 0.0     # subtracted when the ship leaves the field
  current:                   # a water current drawn per episode (SPEC.md, "Beyond the paper"); set by the task group
    max_speed: 0.0           # m/s: speed uniform in [0, max_speed], direction uniform; 0 = off (the paper's task)
  course:                    # the gates to pass in order; set by the task group
    name: paper              # paper (the one gate of env.params, not observed) | slalom | random | custom (gates below)
    gates: []                # custom: [[ax, ay, bx, by], ...] in metres, passed in this order
    num_gates: 3             # random: gates per course, drawn per episode
    gate_length: 100.0       # random: length of each gate, m
    min_spacing: 250.0       # random: least distance between consecutive gate centres, m
    centre_low: 150.0        # random: gate centres uniform in [centre_low, centre_high]^2, m
    centre_high: 850.0

collector:
  frames_per_batch: 1024     # ship-steps collected between optimisation phases
  total_frames: 163840       # most frames (ship-steps) to train, 160 batches; early stopping may end sooner
  init_random_frames: 10240  # warm-up frames with uniform random actions (kept in the buffer)
  n_steps: 1                 # n-step returns: each stored transition sums up to n rewards (fewer where its episode or the batch ends) and bootstraps from the observation that many steps on (shiprl/training/n_step.py); 1 = the paper's TD(0); DDPG, TD3 and SAC on the gate from random starts: 5 (conf/algo_task_init/), NAF keeps 1 (docs/training.md, "n-step returns")

replay_buffer:               # TorchRL's TensorDictReplayBufferConfig
  batch_size: 256            # transitions per optimisation step
  storage:
    max_size: 1000000        # replay capacity in transitions (LazyTensorStorage)

prioritized_replay:          # prioritised experience replay (Schaul et al. 2016, proportional; shiprl/training/prioritized.py)
  alpha: 0.0                 # priority exponent: a transition is drawn with probability ~ (priority + eps)^alpha, its priority
                             # the squared TD error the loss writes (SAC: its absolute value); 0 = uniform replay (off)
  beta: 0.4                  # importance-sampling exponent at the first frame (0: no correction, 1: full) ...
  beta_end: 1.0              # ... annealed linearly to this ...
  annealing_frames: 163840   # ... over this many frames (the default run's length; a number, not the run's length,
                             # so a resume that lengthens the run keeps the schedule of the uninterrupted run)
  eps: 1.0e-6                # added to each priority, so no stored transition has probability 0

optimizer:                   # TorchRL's AdamConfig; learning rates come from algo.*_lr / algo.lr
  eps: 1.0e-8                # Adam epsilon (torch's default; TorchRL's config defaults to 1e-4)
  fused: true                # torch's fused Adam kernel (measured faster than the default for-loop; docs/speed.md)

compile:                     # torch.compile (docs/speed.md): 20-56 s of compiling for at most 1.4x here, so off
  enabled: false             # compile the whole update (losses, backward, Adam) and the collector's policy
  mode: null                 # torch.compile mode: null | reduce-overhead | max-autotune
  cudagraphs: false          # CUDA only: CudaGraphModule around the compiled update (refused on the CPU)
  policy: true               # with enabled: compile the collector's policy too

exploration:                 # the noise of algo.noise, on the normalised action a / max_rate
  theta: 0.15                # mean reversion
  sigma: 1.0                 # noise scale
  dt: 1.0                    # time step of the discrete OU process (1 = the DDPG paper's form)
  eps_init: 1.0              # initial multiplier of the noise
  eps_end: 0.1               # final multiplier, reached after annealing_frames (= eps_init: no annealing)
  annealing_frames: 1600000  # frames (ships x steps) over which the multiplier goes from eps_init to eps_end;
                             # 100000 steps of the 16 ships: the schedule the results were measured with (docs/training.md, "The exploration schedule");
                             # the noise stays near eps_init within a run: annealed over 100000 frames it was no better for
                             # DDPG and TD3 and much worse for DDPG under the current (docs/training.md, "The exploration schedule")
  gaussian_std: 0.1          # std of the Gaussian noise (algo.noise=gaussian; the TD3 paper's 0.1)

eval:                        # greedy (noise-free) evaluation; init=fixed uses the fixed start for both sets
  every_frames: 10240        # periodic validation interval in frames (0: only at the end, with early_stop off)
  validation_starts: 500     # random starts of the periodic validation (model selection, early stopping)
  validation_seed: 2024      # seed of the validation starts (must differ from test_seed)
  test_starts: 1000          # random starts of the final test of policy.pt and policy_last.pt (summary.json)
  test_seed: 12345           # seed of the test starts (the same for every run; nothing is tuned on it)
  target_success: 0.97       # summary.json reports the frames and time to the first validation at this success
  background: auto           # validate in a second process on a spare core while training goes on (the same rows and selection): auto = on the CPU when this process may use more than one core (threads taking every core lend it one while it runs) | true | false (in the training process)
  background_batches: 3      # collector batches trained while a background validation runs; its result (selection, early stop) is taken after them
  save_policies: false       # also export every validated greedy policy as validated/policy_<frames>.pt (policy.pt's contract), for selection studies (python -m shiprl.selection)

trainer:
  updates_per_frame: 0.25    # optimisation steps per collected frame
  log_every_frames: 1024     # interval of the logger's scalars, in frames
  checkpoint_every_frames: 100000  # checkpoint interval in frames (one more at the end)
  keep_checkpoints: 1        # newest checkpoints kept in checkpoints/
  progress_bar: true         # tqdm progress bar on stderr
  trajectory_stride: 10      # keep every n-th position of training episodes for the figures
  figures: true              # write the run's figures at the end of training
  select_best: true          # policy.pt = the best validated policy (false: the last one); policy_last.pt is always the last
  lr_schedule: constant      # learning rates over training: constant | linear (SB3's linear schedule, on frames: from algo.*_lr down to lr_end_fraction of them at collector.total_frames; validated lower for NAF and SAC, docs/training.md)
  lr_end_fraction: 0.0       # linear: the fraction of the configured rates reached at collector.total_frames, in [0, 1]
  policy_average: 0.0        # decay of an exponential moving average of the greedy policy's weights, updated every optimisation step; validated, selected and exported instead of the online policy (0: off; e.g. 0.999 averages over about 1000 updates; docs/training.md)
  early_stop:                # stop training early, judged on the periodic validation (null = off)
    target_success: 0.97     # stop once validation success reaches this (init=fixed: 1.0, the start passes; null, the whole budget: NAF, and DDPG and TD3 on the gate, from random starts)
    patience: null           # stop after this many validations without a better policy
    patience_from_success: 0.9   # ... counted only once the best validation success has reached this, so a run that has not learned yet (validations of a few %) is never stopped by it (null: from the first validation)

demonstrations:              # episodes of a search controller in the replay buffer before training (shiprl/training/demonstrations.py)
  episodes: 0                # starts demonstrated (0: none); the controller's passing episodes are stored, whole
  starts: edge               # edge: near a wall, heading out (env.edge_starts.width deep) | random: uniform, as the paper's
  seed: 99                   # seed of the demonstration starts (not eval.validation_seed or eval.test_seed)

hydra:
  help:
    app_name: shiprl
    template: |-
      shiprl: learn to steer an underactuated ship through a gate (DDPG, NAF, TD3, SAC).

      Usage: python -m shiprl [group=option ...] [key=value ...]
             python -m shiprl -m algo=ddpg,naf init=fixed,random seed=0,1,2   (a sweep)
             python -m shiprl --cfg job                                   (print the config)
             python -m shiprl.resume RUN_DIR collector.total_frames=N     (continue a run)

      == Configuration groups ==
      task: gate, current, slalom, random_course   what to steer (conf/task/)
      algo: ddpg, naf, sac, td3            the learner (conf/algo/)
      init: fixed, random                  the start states (conf/init/)
      algo_task: naf_current, naf_slalom, naf_random_course, sac_current   a learner's settings for one task, loaded by itself
      algo_init: naf_fixed, naf_random     a learner's settings for one kind of start, loaded by itself
      algo_task_init: naf_gate_random, ddpg_gate_random, td3_gate_random, sac_gate_random   a learner's settings for one task and kind of start, loaded by itself
      optimizer: adam, adamw, ...          TorchRL's registered optimizer configs
      logger: csv, tensorboard, wandb, ... TorchRL's loggers (the package must be installed)
      hydra/launcher: basic, joblib        run sweep jobs one by one or in parallel
                      slurm, ray_local, ray_cluster   on a cluster (extras slurm, ray; README)
      hydra/sweeper: basic, tune           grid sweeps, or an Optuna search (extra tune)

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG
  job:
    chdir: false             # runs resolve paths from where they were started
  callbacks:
    refuse_used_run_folder:  # a new run (or sweep) never writes into a folder that holds a run (shiprl/run_guard.py)
      _target_: shiprl.run_guard.RefuseUsedRunFolder
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
