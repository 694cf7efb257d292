# @package _global_
# The earlier, dynamically similar pipeline (kept for comparison and for policies trained with it): limits
# that scale with the mass below each joint and clamp only the spring part, the paper's energy term with one k,
# the clip's clock, world-frame hands and feet, the mesh's leg splay and rest-pose geometry, rest overlaps
# filtered for the whole batch, θ from the distance ‖Δβ‖. `python train.py physiology=similar ...`
control:
  strength: similar
reward:
  energy: similar
  feet: similar
  theta_mode: similar
env:
  timing: similar
body:
  thigh_tissue: 0.0
  straighten_legs: false
  rest_overlap: batch
