"""shapeverse_warp.rl: PPO (rsl_rl-shaped, CleanRL-readable) behind the VecEnv seam. See docs/PPO.md."""

from shapeverse_warp.rl.ppo import PPO, PPOConfig
from shapeverse_warp.rl.runner import OnPolicyRunner, load_policy
from shapeverse_warp.rl.vec_env import VecEnv

__all__ = ["PPO", "PPOConfig", "OnPolicyRunner", "VecEnv", "load_policy"]
