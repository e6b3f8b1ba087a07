"""Evaluation: batched greedy rollouts, the baseline controllers, the evaluation of a controller
on a set of start states and the ONNX export of a policy (checked against the TorchScript one)."""
