defaults:
  - schema
  - _self_
# Humanoid imitation: small, slowly adapting exploration (σ = 0.1 on actions in [-1, 1], i.e. 0.05 rad of
# PD-target noise with control.action_scale 0.5) and a fixed learning rate, as imitation controllers such
# as PHC use. The adaptive-KL schedule drove the rate to its floor within one iteration here: 51 action
# dimensions make even small Adam steps exceed a KL of 0.01.
num_steps_per_env: 24
init_noise_std: 0.1
schedule: fixed
learning_rate: 5.0e-5
# Learner throughput switches, all off by default (docs/PPO.md; compare them with
# benchmarks/train_throughput.py --variants):
# fused_optimizer: fused CUDA Adam (foreach Adam on the CPU); may differ from the default Adam in the last
#   bits; checkpoints load across kinds.
# tf32: TF32 float32 matmuls on CUDA (process-wide flag, set when the runner is built); nothing on the CPU.
# graph_rollout: the rollout's per-step policy work (normalize, sample, value, normalizer accumulation)
#   replayed as one CUDA graph; the same values as eager; on the CPU it runs eagerly (warned once).
fused_optimizer: false
tf32: false
graph_rollout: false
