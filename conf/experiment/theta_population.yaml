# @package _global_
# The θ-conditioned population: one policy for the whole imitation ↔ energy trade-off and any adult body.
# θ is observed; at every reset it is, with probability 0.5, drawn uniformly from [0, 1), else the body's
# shape θ = min(1, 0.25 · ‖Δβ‖) (1 at the corners of |β| ≤ 3). Bodies: the five presets (a quarter of the
# envs) and 3000 bodies drawn uniformly from |β0|, |β1| ≤ 3, male and female. Starts from the shipped
# population policy (its input layer widened by a zero-weight θ column, so it starts out walking).
body:
  bodies: [base, small_1, small_2, large_1, large_2]
  random_count: 3000
  random_beta_max: 3.0
  preset_fraction: 0.25
reward:
  theta_scale: 0.25
  theta_max: 1.0
  theta_sample_probability: 0.5
env:
  observe_theta: true
train:
  init: pretrained:walk_population
  finetune:
    # 4096 envs on CUDA move the policy by KL ≈ 0.015 per iteration at the fixed lr (measured on the
    # population run): keep it, with a KL early stop as a guard; the CPU keeps the small-batch bound.
    schedule: ${sv.by_device:${train.device},fixed,adaptive}
    learning_rate: 5.0e-5
    max_kl: ${sv.by_device:${train.device},0.05,0.002}
