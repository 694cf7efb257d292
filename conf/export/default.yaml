defaults:
  - schema
  - _self_
usd: true
usd_path: rollout.usdc
preview: true
report: true
seconds: 6.0
