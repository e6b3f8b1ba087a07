# MLflow through TorchRL's MLFlowLogger (pip install mlflow); TorchRL registers csv,
# tensorboard, wandb and trackio itself.
_target_: torchrl.record.loggers.mlflow.MLFlowLogger
exp_name: ???                # set by the trainer: <algo>_<init>_seed<seed>
tracking_uri: file:${hydra:runtime.output_dir}/mlruns  # where runs are recorded
