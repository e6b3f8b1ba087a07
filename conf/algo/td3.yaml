# TD3 (Fujimoto et al., 2018): DDPG's networks with twin critics, target policy smoothing and
# a delayed actor update; TorchRL's TD3Loss. Hyperparameters are the TD3 paper's, except the
# actor's learning rate (DDPG's 1e-4, by measurement) and the paper's OU exploration noise.
defaults:
  - td3_schema
name: td3                    # learner name (shiprl.algorithms.ALGORITHMS)
gamma: 0.99                  # discount factor
tau: 0.005                   # soft target update rate (applied with each actor update)
features: gate               # network input: "gate" (normalised state + bearing and distance to the gate), "cog" (gate + the course-over-ground pursuit's heading error under a current), "wall" (gate + the nearness of each wall) or "state"
noise: ou                    # exploration noise: ou (the paper's) | gaussian | none (see the exploration section)
prior: none                  # none | pursuit | cog_pursuit: learn a correction added to that baseline's action (residual learning; shiprl/training/residual.py)
clip_grad_norm: null         # gradient-norm clipping (null = none)
actor_hidden: [200, 200]     # actor hidden layers (ReLU), tanh output (the paper's DDPG sizes)
critic_hidden: [400, 300]    # each critic's hidden layers; the action enters at the second one
actor_lr: 1.0e-4             # actor learning rate (Adam); the TD3 paper's 1e-3 saturated the actor here (README)
critic_lr: 1.0e-3            # critics' learning rate (Adam)
actor_final_init: 3.0e-3     # uniform init bound of the actor's last layer
critic_final_init: 3.0e-4    # uniform init bound of the critics' last layer
critic_norm: none            # none (the paper's) | layer: a LayerNorm on each of the critics' hidden layers, before the ReLU (TorchRL's loss then, not the fused one)
policy_delay: 2              # the actor and the targets are updated every policy_delay-th step
policy_noise: 0.2            # std of the target policy smoothing noise, on a / max_rate
noise_clip: 0.5              # the smoothing noise is clipped to +-noise_clip, on a / max_rate
loss_function: l2            # critic regression loss: l2 (the paper's) | l1 | smooth_l1
fused_loss: true             # one shared critic pass (shiprl.algorithms.fused); false: TorchRL's loss as it is
actor_bound: null            # |the actor's pre-tanh output| beyond this (e.g. 3) is penalised, so tanh cannot saturate for good (null = off)
actor_bound_coef: 1.0        # weight of that penalty, mean squared excess
