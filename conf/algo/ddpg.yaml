# DDPG (Lillicrap et al., 2016) with the paper's sizes; TorchRL's DDPGLoss.
defaults:
  - ddpg_schema
name: ddpg                   # learner name (shiprl.algorithms.ALGORITHMS)
gamma: 0.99                  # discount factor
tau: 0.001                   # soft target update rate
features: gate               # network input: "gate" (normalised state + bearing and distance to the gate), "cog" (gate + the course-over-ground pursuit's heading error under a current), "wall" (gate + the nearness of each wall) or "state"
noise: ou                    # exploration noise: ou (the paper's) | gaussian | none (see the exploration section)
prior: none                  # none | pursuit | cog_pursuit: learn a correction added to that baseline's action (residual learning; shiprl/training/residual.py)
clip_grad_norm: null         # gradient-norm clipping (null = none)
actor_hidden: [200, 200]     # actor hidden layers (ReLU), tanh output
critic_hidden: [400, 300]    # critic hidden layers; the action enters at the second one
actor_lr: 1.0e-4             # actor learning rate (Adam)
critic_lr: 1.0e-3            # critic learning rate (Adam)
actor_final_init: 3.0e-3     # uniform init bound of the actor's last layer
critic_final_init: 3.0e-4    # uniform init bound of the critic's last layer
critic_norm: none            # none (the paper's) | layer: a LayerNorm on each of the critic's hidden layers, before the ReLU (TorchRL's loss then, not the fused one)
fused_loss: true             # one shared critic pass (shiprl.algorithms.fused); false: TorchRL's loss as it is
actor_bound: 3.0             # |the actor's pre-tanh output| beyond this is penalised, so tanh cannot saturate for good (null = off); chosen on validation (docs/results.md, "Choosing the defaults")
actor_bound_coef: 1.0        # weight of that penalty, mean squared excess
