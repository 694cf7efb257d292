defaults:
  - schema
  - _self_
num_envs: ${train.num_envs}
max_episode_length: 300
seed: ${train.seed}
# Policy frames k >= 2 whose reference (clip time t + k·dt) is appended to the observation, e.g. [2, 4, 10].
future_frames: []
