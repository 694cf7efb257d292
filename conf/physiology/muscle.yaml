# @package _global_
# Body shape changes how a body walks (docs/PHYSIOLOGY.md): strength from muscle (fat-free mass), an effort
# term every body and the legs feel, a clip rate and a step width the body chooses, thighs whose soft tissue
# grows with BMI, and θ from what the body lacks (girth, strength). Each part has its own switch; the
# `similar` file sets every one of them to the earlier behaviour, for comparison.
control:
  strength: muscle
reward:
  energy: effort
  feet: heading
  theta_mode: need
env:
  timing: free
body:
  thigh_tissue: 0.003
  straighten_legs: true
  rest_overlap: per_body
