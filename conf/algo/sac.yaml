# SAC (Haarnoja et al., 2018, "Algorithms and Applications"): tanh-Gaussian actor, twin
# critics, learned entropy temperature; TorchRL's SACLoss. Hyperparameters are the SAC paper's
# (network sizes are this paper's, as for the other learners). No added exploration noise:
# the collector samples from the actor; the exported policy is its deterministic mean.
defaults:
  - sac_schema
name: sac                    # learner name (shiprl.algorithms.ALGORITHMS)
gamma: 0.99                  # discount factor
tau: 0.005                   # soft target update rate of the critics
features: gate               # network input: "gate" (normalised state + bearing and distance to the gate), "cog" (gate + the course-over-ground pursuit's heading error under a current), "wall" (gate + the nearness of each wall) or "state"
noise: none                  # exploration: none, the stochastic actor explores (ou | gaussian add noise)
prior: none                  # none | pursuit | cog_pursuit: learn a correction added to that baseline's action (residual learning; shiprl/training/residual.py)
clip_grad_norm: null         # gradient-norm clipping (null = none)
actor_hidden: [200, 200]     # actor hidden layers (ReLU); heads for the Gaussian's loc and scale
critic_hidden: [400, 300]    # each critic's hidden layers; the action enters at the second one
actor_lr: 3.0e-4             # actor learning rate (Adam)
critic_lr: 3.0e-4            # critics' learning rate (Adam)
alpha_lr: 3.0e-4             # learning rate of log(alpha), the entropy temperature
alpha_init: 1.0              # initial temperature alpha
learn_alpha: true            # tune alpha towards target_entropy (false: alpha stays alpha_init)
target_entropy: auto         # target policy entropy, nats of the rate in rad/s; auto = minus the action dimension on the action normalised to [-1, 1], as SB3 does (-1 + log(max_rate) = -2.34)
actor_final_init: 3.0e-3     # uniform init bound of the actor's last layer
critic_final_init: 3.0e-4    # uniform init bound of the critics' last layer
critic_norm: none            # none (the paper's) | layer: a LayerNorm on each of the critics' hidden layers, before the ReLU (TorchRL's loss then, not the fused one)
loss_function: l2            # critic regression loss: l2 (the paper's) | l1 | smooth_l1
fused_loss: true             # SACLoss's losses with the critics' work shared (shiprl.algorithms.fused); false: TorchRL's loss as it is
actor_bound: null            # |the actor's pre-tanh output| beyond this (e.g. 3) is penalised, so tanh cannot saturate for good (null = off)
actor_bound_coef: 1.0        # weight of that penalty, mean squared excess
