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
  # How body shape acts on the walk: muscle (strength from fat-free mass and the rest, docs/PHYSIOLOGY.md) or
  # similar (the earlier, dynamically similar pipeline): `physiology=similar`.
  - physiology: muscle
  - _self_

# Evaluation only: the checkpoint to load (`python evaluate.py checkpoint=PATH`).
checkpoint: null

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
