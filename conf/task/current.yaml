# @package _global_
# The paper's gate under a water current drawn per episode (SPEC.md, "Beyond the paper"):
# speed uniform in [0, 2] m/s (two thirds of the ship's speed), any direction; the
# observation gains the ground velocity (u, v).
env:
  current:
    max_speed: 2.0           # m/s
  course:
    name: paper              # the single gate of env.params
