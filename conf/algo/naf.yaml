# NAF (Gu et al., 2016): one Q network with V, mu and L heads; shiprl's NAFLoss.
defaults:
  - naf_schema
name: naf                    # learner name (shiprl.algorithms.ALGORITHMS)
gamma: 0.99                  # discount factor
tau: 0.001                   # soft target update rate
features: gate               # network input: "gate" (normalised state + bearing and distance to the gate), "cog" (gate + the course-over-ground pursuit's heading error under a current), "wall" (gate + the nearness of each wall) or "state"
noise: ou                    # exploration noise: ou (the paper's) | gaussian | none (see the exploration section)
prior: none                  # none | pursuit | cog_pursuit: learn a correction added to that baseline's action (residual learning; shiprl/training/residual.py)
fused_loss: true             # NAFLoss's values and gradients bit for bit, without its tensordict work (shiprl.algorithms.fused); false: NAFLoss as it is
clip_grad_norm: 1.0          # gradient-norm clipping, guards against P blowing up (null = none)
hidden: [200, 200]           # hidden layers (ReLU) shared by the V, mu and L heads
lr: 1.0e-3                   # learning rate (Adam)
final_init: 3.0e-4           # uniform init bound of the heads' last layers
log_diag_clamp: 5.0          # |log diag(L)| is clamped to this, so P stays in [e^-10, e^10]
mu_squash: tanh              # how mu stays within the rate bound: tanh (Gu et al.'s mu = tanh(head)) | clip (mu = the head, the greedy action clip(mu), V at it: no saturation; shiprl/models.py, NAFNetwork)
mu_bound: null               # |pre-tanh mu| beyond this (e.g. 3) is penalised, so tanh cannot saturate for good (null = off; shiprl/objectives/naf.py)
mu_bound_coef: 1.0           # weight of that penalty, mean squared excess
