"""Simulation faults during training: a world whose state is poisoned mid-rollout (NaN, or a finite but
exploded velocity) is detected on device by the termination kernel (cause 5, "invalid"), reset on the
reference, kept out of the rewards, and counted in the logs (``env/termination/invalid`` in metrics.csv);
the other worlds and the learner carry on and the parameters stay finite.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from shapeverse_warp.env.factory import make_env
from shapeverse_warp.env.imitation_env import EnvConfig
from shapeverse_warp.rl.ppo import PPOConfig
from shapeverse_warp.rl.runner import OnPolicyRunner

STEPS_PER_ENV = 8
ENV_COUNT = 2
POISONED_WORLD = 1
POISON_STEP = 3  # global env step (of 2 x 8) before which the state is poisoned
_ENVS = {}


def _env():
    """One tiny env, built once (construction and graph capture take seconds on a CPU)."""
    if "env" not in _ENVS:
        # No early termination: only an invalid state can end an episode in these 16 frames.
        _ENVS["env"] = make_env(["base"], "walk", EnvConfig(num_envs=ENV_COUNT, seed=5, early_termination=False,
                                                            max_episode_length=1000), device="cpu")
    return _ENVS["env"]


def _ppo_cfg() -> PPOConfig:
    return PPOConfig(num_steps_per_env=STEPS_PER_ENV, num_learning_epochs=2, num_mini_batches=2,
                     actor_hidden_dims=[32, 32], critic_hidden_dims=[32, 32])


class PoisonOnce:
    """Wraps ``env.step``: before step ``POISON_STEP`` writes ``value`` into one DOF of one world's joint
    velocities (``env.state.joint_qd``), as a solver blow-up would; records what each step returned."""

    def __init__(self, env, value: float):
        self.env = env
        self.value = value
        self.step_count = 0
        self.causes: list[np.ndarray] = []
        self.rewards: list[torch.Tensor] = []
        self.inner = env.step

    def __call__(self, actions):
        if self.step_count == POISON_STEP:
            qd = self.env.state.joint_qd.numpy()
            qd[POISONED_WORLD * self.env.sim.dof_count + 7] = self.value  # a hip DOF of that world
            self.env.state.joint_qd.assign(qd)
        self.step_count += 1
        obs, rewards, dones, extras = self.inner(actions)
        self.causes.append(self.env.cause_t.cpu().numpy().copy())
        self.rewards.append(rewards.clone())
        return obs, rewards, dones, extras


@pytest.mark.parametrize("value", [float("nan"), 1.0e5], ids=["nan", "exploded_velocity"])
def test_poisoned_world_is_reset_and_counted(value, tmp_path, monkeypatch):
    env = _env()
    env.reset()
    poison = PoisonOnce(env, value)
    monkeypatch.setattr(env, "step", poison)
    runner = OnPolicyRunner(env, _ppo_cfg(), log_dir=tmp_path, device="cpu", seed=1, progress_bar=False)
    runner.learn(2, save_interval=0)
    runner.close()
    assert runner.iteration == 2 and poison.step_count == 2 * STEPS_PER_ENV

    # Detected on the step after the poisoning, in that world only (cause 5 = invalid), then reset: the
    # world runs again (cause 0) on the following steps.
    causes = np.stack(poison.causes)
    assert causes[POISON_STEP, POISONED_WORLD] == 5, causes[:, POISONED_WORLD]
    assert (causes[POISON_STEP + 1:, POISONED_WORLD] == 0).all(), causes[:, POISONED_WORLD]
    assert (np.delete(causes, POISON_STEP, axis=0) == 0).all(), causes
    assert (causes[:, 1 - POISONED_WORLD] == 0).all()
    # Rewards stay finite; the invalid world's reward of that step is zero.
    rewards = torch.stack(poison.rewards)
    assert torch.isfinite(rewards).all()
    assert float(rewards[POISON_STEP, POISONED_WORLD]) == 0.0

    for name, tensor in runner.actor_critic.state_dict().items():
        assert torch.isfinite(tensor).all(), name
    assert torch.isfinite(runner.normalizer.mean).all() and torch.isfinite(runner.normalizer.var).all()

    with open(tmp_path / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [int(row["iteration"]) for row in rows] == [1, 2]
    invalid = [float(row["env/termination/invalid"]) for row in rows]
    # The log is the per-step fraction of envs, averaged over the iteration: 1 env of 2 on 1 step of 8.
    assert invalid[0] == pytest.approx(1.0 / (ENV_COUNT * STEPS_PER_ENV))
    assert invalid[1] == 0.0
    for row in rows:
        for key, text in row.items():
            if text not in ("", None) and key != "iteration":
                assert np.isfinite(float(text)), (key, text)
    assert (tmp_path / "checkpoints" / "model_2.pt").is_file()
