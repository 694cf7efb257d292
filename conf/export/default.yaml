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
