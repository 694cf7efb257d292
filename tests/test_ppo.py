"""PPO learner: GAE against hand-computed numbers, the normalizer against NumPy, learning on the toy task,
checkpoints (exact resume, size mismatch, atomic writes), metrics.csv."""

import csv
import types

import numpy as np
import pytest
import torch
from toy_env import ToyPointMassEnv

from shapeverse_warp.atomic import atomic_write
from shapeverse_warp.errors import CheckpointError, ConfigError
from shapeverse_warp.rl.normalizer import EmpiricalNormalizer
from shapeverse_warp.rl.ppo import PPOConfig, gaussian_kl
from shapeverse_warp.rl.runner import MetricsCSV, OnPolicyRunner, load_policy, resolve_checkpoint
from shapeverse_warp.rl.storage import RolloutStorage, compute_gae

torch.set_num_threads(1)


def test_gae_hand_computed():
    gamma, lam = 0.9, 0.5  # γλ = 0.45
    # Env 0: a termination (done, no bootstrap) at t = 1; V(s_3) = 2.0.
    #   t=2: δ = 3 + 0.9·2.0 − 1.5 = 3.3                 A = 3.3
    #   t=1: done, δ = 2 − 1.0 = 1.0                       A = 1.0
    #   t=0: δ = 1 + 0.9·1.0 − 0.5 = 1.4                  A = 1.4 + 0.45·1.0 = 1.85
    #   returns A + V = 2.35, 2.0, 4.8
    # Env 1: a time-out at t = 0 with V(final_obs) = 4.0: the runner bootstraps r_0 = 1 + 0.9·4.0 = 4.6,
    #   and GAE treats the step as done; V(s_3) = 1.0.
    #   t=2: δ = −1 + 0.9·1.0 − 0.0 = −0.1                A = −0.1
    #   t=1: δ = 0 + 0.9·0.0 − 1.0 = −1.0                 A = −1.0 + 0.45·(−0.1) = −1.045
    #   t=0: done, δ = 4.6 − 2.0 = 2.6                     A = 2.6
    #   returns 4.6, −0.045, −0.1
    raw_rewards = torch.tensor([[1.0, 1.0], [2.0, 0.0], [3.0, -1.0]])
    time_outs = torch.tensor([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    final_values = torch.tensor([[0.0, 4.0], [0.0, 0.0], [0.0, 0.0]])
    rewards = raw_rewards + gamma * final_values * time_outs
    values = torch.tensor([[0.5, 2.0], [1.0, 1.0], [1.5, 0.0]])
    dones = torch.tensor([[False, True], [True, False], [False, False]])
    last_values = torch.tensor([2.0, 1.0])
    advantages, returns = compute_gae(rewards, values, dones, last_values, gamma, lam)
    torch.testing.assert_close(advantages, torch.tensor([[1.85, 2.6], [1.0, -1.045], [3.3, -0.1]]))
    torch.testing.assert_close(returns, torch.tensor([[2.35, 4.6], [2.0, -0.045], [4.8, -0.1]]))


def test_storage_minibatches_cover_the_batch_once():
    storage = RolloutStorage(num_steps=5, num_envs=3, num_obs=2, num_actions=1)
    for t in range(5):
        ids = torch.arange(3, dtype=torch.float32) + 10 * t
        storage.add(torch.stack([ids, -ids], 1), ids[:, None], ids, ids, ids[:, None], ids[:, None], ids,
                    torch.zeros(3, dtype=torch.bool))
    storage.compute_returns(torch.zeros(3), 0.99, 0.95, normalize_advantages=False)
    seen = torch.cat([batch.obs[:, 0] for batch in storage.minibatches(4)])  # 15 rows in 4, 4, 4, 3
    assert sorted(seen.tolist()) == sorted(storage.obs[..., 0].flatten().tolist())
    with pytest.raises(IndexError):
        storage.add(*[storage.obs[0]] * 8)


def test_normalizer_matches_numpy_over_batches(rng):
    batches = [rng.normal(loc=[3.0, -1.0], scale=[0.5, 4.0], size=(count, 2)) for count in (7, 40, 1, 13)]
    normalizer = EmpiricalNormalizer(2, clip=100.0)
    for batch in batches[:2]:
        normalizer.update(torch.tensor(batch, dtype=torch.float32))
    for batch in batches[2:]:  # several accumulates, one commit
        normalizer.accumulate(torch.tensor(batch, dtype=torch.float32))
    normalizer.commit()
    union = np.concatenate(batches).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(normalizer.mean.numpy(), union.mean(0), rtol=1e-10)
    np.testing.assert_allclose(normalizer.var.numpy(), union.var(0), rtol=1e-10)
    assert float(normalizer.count) == 61
    x = torch.tensor([[3.5, 7.0]])
    expected = (x.double().numpy() - union.mean(0)) / np.sqrt(union.var(0) + 1e-8)
    np.testing.assert_allclose(normalizer(x).numpy(), expected, rtol=1e-5)
    assert normalizer.mean.dtype == torch.float64 and "mean" in normalizer.state_dict()

    merged = EmpiricalNormalizer(2)
    merged.merge(len(batches[0]), batches[0].mean(0), batches[0].var(0))
    merged.merge(len(batches[1]), batches[1].mean(0), batches[1].var(0))
    both = np.concatenate(batches[:2])
    np.testing.assert_allclose(merged.var.numpy(), both.var(0), rtol=1e-10)
    clipped = EmpiricalNormalizer(2, clip=2.0)
    assert float(clipped(torch.tensor([[50.0, -50.0]])).abs().max()) == 2.0


def test_gaussian_kl_matches_closed_form_1d():
    # KL(N(0, 1) ‖ N(1, 2²)) = ln 2 + (1 + 1) / 8 − 1/2 = 0.693147 − 0.25 = 0.443147
    kl = gaussian_kl(torch.tensor([[0.0]]), torch.tensor([[1.0]]), torch.tensor([[1.0]]), torch.tensor([[2.0]]))
    assert abs(float(kl) - 0.4431472) < 1e-6


def test_config_validation_names_the_field():
    with pytest.raises(ConfigError, match="ppo.lam"):
        PPOConfig(lam=1.5).validate()
    with pytest.raises(ConfigError, match="ppo.advantage_normalization"):
        PPOConfig(advantage_normalization="sometimes").validate()


def _toy_cfg(**overrides):
    values = dict(num_steps_per_env=32, num_learning_epochs=5, num_mini_batches=4, learning_rate=1e-3,
                  init_noise_std=0.5, actor_hidden_dims=[64, 64], critic_hidden_dims=[64, 64])
    values.update(overrides)
    return PPOConfig(**values)


def test_ppo_learns_the_toy_task():
    # Returns over a 100-step episode (reward in (0, 1] per step): the zero-force policy scores ≈ 24 and a
    # hand-tuned PD controller ≈ 85 on this task. After 40 iterations of 64 envs × 32 steps (~3-6 s here)
    # five seeds measured 62-79; the threshold 50 leaves room for run-to-run noise of the last-100 mean.
    env = ToyPointMassEnv(64, seed=1)
    runner = OnPolicyRunner(env, _toy_cfg(), log_dir=None, seed=0, progress_bar=False)
    runner.learn(1, save_interval=0)
    early_step_reward = runner.last_metrics["reward/step_mean"]
    runner.learn(39, save_interval=0)
    final = runner.last_metrics["episode/return_mean"]
    assert final > 50.0, final
    assert runner.last_metrics["reward/step_mean"] > early_step_reward


def _params(runner):
    return {k: v.clone() for k, v in runner.actor_critic.state_dict().items()}


def test_resume_is_exact(tmp_path):
    cfg = _toy_cfg(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2)

    uninterrupted = OnPolicyRunner(ToyPointMassEnv(8, seed=3), cfg, log_dir=None, seed=5, progress_bar=False)
    uninterrupted.learn(4, save_interval=0)

    first = OnPolicyRunner(ToyPointMassEnv(8, seed=3), cfg, log_dir=tmp_path, seed=5, progress_bar=False)
    first.learn(2, save_interval=1)
    first.close()
    checkpoints = tmp_path / "checkpoints"
    assert (checkpoints / "latest").read_text().strip() == "model_2.pt"
    assert {p.name for p in checkpoints.iterdir()} == {"model_1.pt", "model_2.pt", "latest"}

    # A fresh process would build a new env (other seed) and runner (other seed): resume restores them.
    resumed = OnPolicyRunner(ToyPointMassEnv(8, seed=77), cfg, log_dir=tmp_path, seed=123, progress_bar=False)
    assert resumed.resume(tmp_path) == checkpoints / "model_2.pt"
    assert resumed.iteration == 2
    resumed.learn(2, save_interval=0)
    resumed.close()
    assert resumed.iteration == 4
    expected, got = _params(uninterrupted), _params(resumed)
    for name in expected:
        torch.testing.assert_close(got[name], expected[name], rtol=0, atol=0, msg=name)
    assert resumed.ppo.learning_rate == uninterrupted.ppo.learning_rate
    torch.testing.assert_close(resumed.normalizer.mean, uninterrupted.normalizer.mean, rtol=0, atol=0)

    with open(tmp_path / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [int(row["iteration"]) for row in rows] == [1, 2, 3, 4]
    for column in ("env/reward/position", "env/termination/time_out", "episode/return_mean",
                   "perf/samples_per_s", "loss/value", "loss/surrogate", "policy/lr", "policy/kl",
                   "policy/action_std", "reward/step_mean"):
        assert column in rows[0], column
    assert any(p.name.startswith("events.out.tfevents") for p in tmp_path.iterdir())

    policy, normalizer, meta = load_policy(checkpoints / "model_2.pt")
    assert meta["num_obs"] == 3 and meta["num_actions"] == 1 and meta["iteration"] == 2
    obs = torch.tensor([[0.3, -0.2, 0.8], [-0.5, 0.1, -0.9]])
    with torch.no_grad():
        first_actions = first.actor_critic.act_inference(first.normalizer(obs))
    torch.testing.assert_close(policy(obs), first_actions)


def test_checkpoint_with_other_obs_size_raises(tmp_path):
    cfg = _toy_cfg(num_steps_per_env=4, num_learning_epochs=1, num_mini_batches=1)
    runner = OnPolicyRunner(ToyPointMassEnv(4, seed=0), cfg, log_dir=None, seed=0, progress_bar=False)
    path = tmp_path / "model.pt"
    runner.save(path)
    other_env = types.SimpleNamespace(num_envs=4, num_obs=5, num_actions=1, device=torch.device("cpu"),
                                      max_episode_length=100)
    other = OnPolicyRunner(other_env, cfg, log_dir=None, seed=0, progress_bar=False)
    with pytest.raises(CheckpointError) as error:
        other.load(path)
    message = str(error.value)
    assert "model.pt" in message and "num_obs" in message and "3" in message and "5" in message
    with pytest.warns(UserWarning, match="warm start"):
        other.load(path, strict_obs=False)  # hidden layers only
    torch.testing.assert_close(other.actor_critic.log_std, runner.actor_critic.log_std)
    (tmp_path / "garbage.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="garbage.pt"):
        other.load(tmp_path / "garbage.pt")
    with pytest.raises(CheckpointError, match="latest"):
        resolve_checkpoint(tmp_path / "nowhere")


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    path = tmp_path / "latest"
    atomic_write(path, lambda file: file.write(b"model_1.pt\n"), durable=True)

    def crash(file):
        file.write(b"model_")
        raise KeyboardInterrupt  # as if killed mid-write

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, crash, durable=True)
    assert path.read_text() == "model_1.pt\n"
    assert [p.name for p in tmp_path.iterdir()] == ["latest"]


def test_metrics_csv_new_keys_extend_the_header(tmp_path):
    metrics = MetricsCSV(tmp_path / "metrics.csv")
    metrics.append({"iteration": 1, "a": 1.5})
    metrics.append({"iteration": 2, "a": 2.5, "b": 7.0})
    metrics.append({"iteration": 3, "b": 8.0})
    with open(tmp_path / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert rows == [{"iteration": "1", "a": "1.5", "b": ""}, {"iteration": "2", "a": "2.5", "b": "7"},
                    {"iteration": "3", "a": "", "b": "8"}]
    # Resuming from iteration 2 drops the row logged after that checkpoint.
    MetricsCSV(tmp_path / "metrics.csv", resume_iteration=2)
    with open(tmp_path / "metrics.csv", newline="") as file:
        assert [row["iteration"] for row in csv.DictReader(file)] == ["1", "2"]


class _TwoStepEnv:
    """Episodes of two steps cut by the time limit; final_obs differ from every reset/step observation."""

    num_envs, num_obs, num_actions, max_episode_length = 2, 1, 1, 2
    device = torch.device("cpu")

    def __init__(self, with_final_obs):
        self.with_final_obs = with_final_obs
        self.count = 0

    def reset(self):
        return torch.tensor([[1.0], [-1.0]])

    def step(self, actions):
        self.count += 1
        time_outs = torch.full((2,), self.count % 2 == 0)
        extras = {"time_outs": time_outs, "log": {"term": 0.5}}
        if self.with_final_obs:
            extras["final_obs"] = torch.tensor([[3.0], [-2.0]])
        return self.reset(), torch.ones(2), time_outs.clone(), extras


@pytest.mark.parametrize("with_final_obs", [True, False])
def test_time_outs_are_bootstrapped(with_final_obs):
    cfg = _toy_cfg(num_steps_per_env=4, normalize_observations=False, gamma=0.9)
    runner = OnPolicyRunner(_TwoStepEnv(with_final_obs), cfg, log_dir=None, seed=0, progress_bar=False)
    runner._collect(runner.env.reset())
    with torch.no_grad():
        if with_final_obs:  # V of the state reached before the reset
            bootstrap = runner.actor_critic.evaluate(torch.tensor([[3.0], [-2.0]]))
        else:  # rsl_rl's approximation: V of the observation the action was taken at
            bootstrap = runner.actor_critic.evaluate(torch.tensor([[1.0], [-1.0]]))
    rewards = runner.storage.rewards
    torch.testing.assert_close(rewards[0], torch.ones(2))
    torch.testing.assert_close(rewards[1], 1.0 + 0.9 * bootstrap)
    torch.testing.assert_close(rewards[3], 1.0 + 0.9 * bootstrap)
    assert runner.storage.dones[1].all() and not runner.storage.dones[2].any()


class _NumpyStateEnv(_TwoStepEnv):
    """An env whose state_dict holds NumPy arrays of several dtypes (as engine-backed envs do)."""

    def __init__(self):
        super().__init__(with_final_obs=True)
        self.joint_q = np.arange(6, dtype=np.float32).reshape(2, 3) * 0.5
        self.counter = np.array([3, 2**40], dtype=np.uint64)

    def state_dict(self):
        return {"joint_q": self.joint_q.copy(), "counter": self.counter.copy(), "count": self.count}

    def load_state_dict(self, state):
        assert isinstance(state["joint_q"], np.ndarray)
        self.joint_q, self.counter, self.count = state["joint_q"], state["counter"], state["count"]

    def get_observations(self):
        return self.reset()


def test_env_state_with_numpy_arrays_round_trips(tmp_path):
    cfg = _toy_cfg(num_steps_per_env=2, num_learning_epochs=1, num_mini_batches=1)
    env = _NumpyStateEnv()
    env.step(None)
    OnPolicyRunner(env, cfg, log_dir=None, seed=0, progress_bar=False).save(tmp_path / "model.pt")
    other = _NumpyStateEnv()
    OnPolicyRunner(other, cfg, log_dir=None, seed=0, progress_bar=False).load(tmp_path / "model.pt")
    np.testing.assert_array_equal(other.joint_q, env.joint_q)
    assert other.counter.dtype == np.uint64 and other.counter[1] == 2**40 and other.count == 1
