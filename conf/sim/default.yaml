defaults:
  - schema
  - _self_
fps: 60.0
substeps: 4
solver: mujoco_warp
iterations: 20
ls_iterations: 10
