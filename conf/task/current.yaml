# @package _global_
# The paper's gate under a water current drawn per episode (SPEC.md, "Beyond the paper"):
# speed uniform in [0, 2] m/s (two thirds of the ship's speed), any direction; the
# observation gains the ground velocity (u, v).
env:
  current:
    max_speed: 2.0           # m/s
  reward:
    kind: track              # equation (2) on the ground track, not the heading: NAF seeds 0-4 reached best validation 0.961 mean (0.950 lowest), against 0.942 (0.926) with the paper's (docs/tasks.md)
  course:
    name: paper              # the single gate of env.params
