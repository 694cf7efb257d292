# shapeverse_warp main config: one group per concern. Experiments are NOT in the defaults list:
# select one with `python train.py +experiment=large_bmi` (conf/experiment/*.yaml).
defaults:
  - config_schema
  - body: default
  - motion: walk
  - sim: default
  - control: default
  - reward: default
  - env: default
  - ppo: default
  - train: default
  - export: default
  - _self_

# Evaluation only: the checkpoint to load (`python evaluate.py checkpoint=PATH`).
checkpoint: null

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
