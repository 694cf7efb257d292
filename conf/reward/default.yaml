defaults:
  - schema
  - _self_
weights: [0.65, 0.1, 0.15, 0.1]   # w_p, w_v, w_e, w_c
scales: [2.0, 0.1, 40.0, 10.0]    # DeepMimic exponent scales
theta_scale: 0.1                  # θ = min(theta_max, theta_scale · ‖β − β_base‖)
theta_max: 0.5
