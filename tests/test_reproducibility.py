"""Reproducibility on the CPU: the same seed gives bit-identical rewards, losses and parameters over the
first iterations; another seed gives other ones.

The seed reaches the run in two places, as in ``train.py`` (``env.seed: ${train.seed}``): the env's reset
phases (``EnvConfig.seed``, used by the reset kernel) and the runner's generators (network initialization,
action sampling, minibatch order). Each run builds a fresh env, as a new process would.
"""

from __future__ import annotations

import csv

import numpy as np
import torch

from shapeverse_warp.env.factory import make_env
from shapeverse_warp.env.imitation_env import EnvConfig
from shapeverse_warp.rl.ppo import PPOConfig
from shapeverse_warp.rl.runner import OnPolicyRunner

ENV_COUNT = 2
STEPS_PER_ENV = 8
ITERATIONS = 2


def _run(seed: int, log_dir) -> dict:
    env = make_env(["base"], "walk", EnvConfig(num_envs=ENV_COUNT, seed=seed), device="cpu")
    rewards = []
    inner = env.step

    def step(actions):
        out = inner(actions)
        rewards.append(out[1].clone())
        return out

    env.step = step
    cfg = PPOConfig(num_steps_per_env=STEPS_PER_ENV, num_learning_epochs=2, num_mini_batches=2,
                    actor_hidden_dims=[32, 32], critic_hidden_dims=[32, 32])
    runner = OnPolicyRunner(env, cfg, log_dir=log_dir, device="cpu", seed=seed, progress_bar=False)
    runner.learn(ITERATIONS, save_interval=0)
    runner.close()
    with open(log_dir / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    return {
        "rewards": torch.stack(rewards).numpy(),
        "metrics": [{k: v for k, v in row.items() if not k.startswith("perf/")} for row in rows],
        "params": {k: v.clone() for k, v in runner.actor_critic.state_dict().items()},
    }


def test_same_seed_same_rewards_other_seed_differs(tmp_path):
    first = _run(3, tmp_path / "a")
    second = _run(3, tmp_path / "b")
    other = _run(4, tmp_path / "c")

    assert first["rewards"].shape == (ITERATIONS * STEPS_PER_ENV, ENV_COUNT)
    assert np.isfinite(first["rewards"]).all() and (first["rewards"] > 0.0).any()
    # Same seed: every per-step reward, every logged scalar (rewards, terminations, losses, KL) and every
    # parameter bit for bit.
    np.testing.assert_array_equal(second["rewards"], first["rewards"])
    assert second["metrics"] == first["metrics"]
    for name, tensor in first["params"].items():
        torch.testing.assert_close(second["params"][name], tensor, rtol=0, atol=0, msg=name)

    # Another seed: other reset phases and other actions, so other rewards from the first step on.
    assert not np.array_equal(other["rewards"][0], first["rewards"][0])
    assert other["metrics"][0]["env/reward/total"] != first["metrics"][0]["env/reward/total"]
