defaults:
  - schema
  - _self_
# Every default is in shapeverse_warp/settings.py (TrainConfig: device auto, init auto, the fine-tune's PPO
# settings). The sizes that follow the device (num_envs, max_iterations, save_interval: settings.BY_DEVICE, CUDA
# values first, CPU values second) are interpolations of the schema.
