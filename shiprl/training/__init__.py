"""Training: the trainer graph built from a composed config, its hooks, the update step, the
``device`` option, residual learning, resuming from a checkpoint, the exported policy and the
value a sweep maximises."""
