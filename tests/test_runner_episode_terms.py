"""The runner sums extras["episode_terms"] over each episode and logs the mean of finished episodes."""

import csv

import torch

from shapeverse_warp.rl.ppo import PPOConfig
from shapeverse_warp.rl.runner import OnPolicyRunner


class CountingEnv:
    """Episodes of exactly 5 steps; the 'imitation' term is 0.5 at every step, so each finished episode has
    an imitation return of 2.5 (hand computed: 5 × 0.5), whatever the actions."""

    num_envs, num_obs, num_actions, max_episode_length = 3, 2, 1, 5
    device = torch.device("cpu")

    def __init__(self):
        self.t = torch.tensor([0, 2, 4])  # staggered clocks

    def reset(self):
        return torch.zeros(self.num_envs, self.num_obs)

    def step(self, actions):
        self.t += 1
        dones = self.t >= 5
        self.t[dones] = 0
        obs = torch.stack([self.t.float(), torch.ones(self.num_envs)], 1)
        extras = {"time_outs": dones.clone(), "log": {},
                  "episode_terms": {"imitation": torch.full((self.num_envs,), 0.5)}}
        return obs, torch.ones(self.num_envs), dones, extras


def test_episode_term_returns_are_logged(tmp_path):
    runner = OnPolicyRunner(CountingEnv(), PPOConfig(num_steps_per_env=10, num_mini_batches=1,
                                                     actor_hidden_dims=[8], critic_hidden_dims=[8]),
                            log_dir=tmp_path, progress_bar=False)
    runner.learn(2, save_interval=0)
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    # Envs started at t = 0, 2, 4: the first "episodes" of envs 1 and 2 are partial (3 and 1 steps logged).
    # From the second iteration every logged episode is whole: mean over the last 100 finished episodes.
    assert float(rows[-1]["episode/imitation_return_mean"]) > 2.0
    first = float(rows[0]["episode/imitation_return_mean"])
    # Iteration 1 finishes: env 2 at step 1 (0.5), env 1 at step 3 (1.5), env 0 at step 5 (2.5),
    # then env 2 at 6 (2.5), env 1 at 8 (2.5), env 0 at 10 (2.5) -> mean 12/6 = 2.0.
    assert abs(first - 2.0) < 1e-6
