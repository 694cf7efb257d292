defaults:
  - schema
  - _self_
usd: true
usd_path: rollout.usdc
preview: true
report: true
seconds: 6.0
# Success over several starts: clip time 0 plus this many seeded random phases per body (8 on CUDA; 2 on
# the CPU, where every extra rollout costs as much as the first).
start_phases: ${sv.by_device:${train.device},8,2}
phase_seed: 0
# θ of every body: null = each body's shape θ (reward.theta_scale · ‖Δβ‖), or a value in [0, 1].
theta: null
# θ study: also roll every body out at each of these θ (e.g. [0,0.25,0.5,0.75,1]); [] = none.
theta_sweep: []
# Random bodies of the shape space evaluated besides body.bodies (a seed other than training's: unseen bodies).
random_bodies: 0
random_seed: 1
