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
  # How body shape acts on the walk (docs/PHYSIOLOGY.md): shape (the default: the muscle physiology with hips
  # abducted by BMI, muscle quality, effort per metre), stride (shape with the stride pace and effort per
  # second: `physiology=stride`), muscle (that of walk_population: `physiology=muscle`) or similar (the
  # earlier, dynamically similar pipeline: `physiology=similar`).
  - physiology: shape
  - _self_

# Evaluation only: the checkpoint to load (`python evaluate.py checkpoint=PATH`).
checkpoint: null

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
