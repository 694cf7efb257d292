defaults:
  - schema
  - _self_
device: auto
# Sizes follow the device: CUDA values first, CPU values second (a few envs, a short run on a 2-core CPU).
num_envs: ${sv.by_device:${train.device},4096,16}
max_iterations: ${sv.by_device:${train.device},1500,150}
save_interval: ${sv.by_device:${train.device},50,10}
seed: 0
resume: false
distributed: false
# auto: fine-tune the shipped policy on the CPU (a walk cannot be learned from scratch there in minutes),
# train from scratch on CUDA. Or scratch, pretrained, pretrained:<name>, a checkpoint path.
init: auto
# PPO settings of a run that starts from a trained policy: the lr adapts to a small KL per minibatch and
# the update stops once KL(π_old‖π) exceeds max_kl (measured: with 16 envs and the fixed lr the shipped
# policy moves by KL 0.3-1.1 per iteration and stops walking within 60 iterations; docs/TRAINING.md).
finetune:
  schedule: adaptive
  desired_kl: 0.001
  min_learning_rate: 1.0e-7
  max_learning_rate: 5.0e-5
  max_kl: 0.002
keep_checkpoints: 5
