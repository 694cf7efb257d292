defaults:
  - schema
  - _self_
fps: 60.0
substeps: 4
solver: mujoco_warp
iterations: 20
ls_iterations: 10
# Self-collision between the pairs that touch in human motion (arms against trunk and thighs, leg against
# leg); "all" checks every non-adjacent pair. Contact capacity follows (sim.world.CAPACITY).
self_collision_pairs: limbs
