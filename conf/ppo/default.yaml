defaults:
  - schema
  - _self_
num_steps_per_env: 24
learning_rate: 3.0e-4
init_noise_std: 0.3
