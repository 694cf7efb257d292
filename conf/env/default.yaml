defaults:
  - schema
  - _self_
num_envs: ${train.num_envs}
max_episode_length: 300
seed: ${train.seed}
