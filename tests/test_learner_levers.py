"""Learner throughput switches (ppo.fused_optimizer, ppo.tf32, ppo.graph_rollout): off by default, same
results where they promise them, checkpoints that load across them, and their config rules.

CPU tests run everywhere; the tests with ``cuda`` in their id need a CUDA device (skipped without)."""

import warnings
from pathlib import Path

import pytest
import torch
from toy_env import ToyPointMassEnv

from shapeverse_warp.errors import ConfigError
from shapeverse_warp.rl import runner as runner_module
from shapeverse_warp.rl.networks import ActorCritic
from shapeverse_warp.rl.normalizer import EmpiricalNormalizer
from shapeverse_warp.rl.ppo import PPOConfig, make_optimizer
from shapeverse_warp.rl.runner import OnPolicyRunner, accumulate_moments

CUDA = pytest.param("cuda:0", id="cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(),
                                                                 reason="needs a CUDA device"))
LEVERS = ("fused_optimizer", "tf32", "graph_rollout")


def _cfg(**overrides):
    values = dict(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2, learning_rate=1e-3,
                  init_noise_std=0.5, actor_hidden_dims=[32, 32], critic_hidden_dims=[32, 32])
    values.update(overrides)
    return PPOConfig(**values)


def _runner(device="cpu", num_envs=16, log_dir=None, seed=5, **overrides):
    return OnPolicyRunner(ToyPointMassEnv(num_envs, device=device, seed=3), _cfg(**overrides), log_dir=log_dir,
                          device=device, seed=seed, progress_bar=False)


def _state(runner):
    """Everything a run's result is made of: parameters, normalizer, optimizer moments, last rollout, lr."""
    state = {f"model.{k}": v.clone() for k, v in runner.actor_critic.state_dict().items()}
    state.update({f"normalizer.{k}": v.clone() for k, v in runner.normalizer.state_dict().items()})
    for index, param_state in runner.ppo.optimizer.state_dict()["state"].items():
        for key in ("exp_avg", "exp_avg_sq"):
            state[f"optimizer.{index}.{key}"] = param_state[key].clone()
    storage = runner.storage
    for name in ("obs", "actions", "log_probs", "values", "mean", "std", "rewards", "advantages", "returns"):
        state[f"storage.{name}"] = getattr(storage, name).clone()
    state["lr"] = torch.tensor(runner.ppo.learning_rate)
    return state


def _assert_identical(got, expected):
    assert got.keys() == expected.keys()
    for name in expected:
        torch.testing.assert_close(got[name], expected[name], rtol=0, atol=0, msg=name)


def test_levers_are_off_by_default():
    cfg = PPOConfig()
    assert [getattr(cfg, name) for name in LEVERS] == [False, False, False]
    optimizer = _runner().ppo.optimizer
    assert not optimizer.defaults["fused"] and optimizer.defaults["foreach"] is None


# ------------------------------------------------------------------------------------- fused optimizer
def test_fused_optimizer_on_cpu_is_foreach_and_trains():
    runner = _runner(fused_optimizer=True)
    assert runner.ppo.optimizer.defaults["foreach"] is True and not runner.ppo.optimizer.defaults["fused"]
    before = {k: v.clone() for k, v in runner.actor_critic.state_dict().items()}
    runner.learn(2, save_interval=0)
    assert runner.iteration == 2
    assert any(not torch.equal(before[k], v) for k, v in runner.actor_critic.state_dict().items())
    assert all(torch.isfinite(v).all() for v in runner.actor_critic.state_dict().values())


@pytest.mark.parametrize("saved_fused, loaded_fused", [(True, True), (False, True), (True, False)])
def test_fused_optimizer_checkpoint_round_trip_cpu(tmp_path, saved_fused, loaded_fused):
    """A checkpoint resumes into either optimizer kind: the optimizer state arrives unchanged and the resumed
    run trains on (foreach and the default loop give the same Adam step, so it ends where an uninterrupted
    run ends)."""
    uninterrupted = _runner(fused_optimizer=saved_fused)
    uninterrupted.learn(3, save_interval=0)

    first = _runner(log_dir=tmp_path, fused_optimizer=saved_fused)
    first.learn(2, save_interval=0)
    first.close()
    saved = first.ppo.optimizer.state_dict()
    resumed = _runner(log_dir=tmp_path, seed=99, fused_optimizer=loaded_fused)
    resumed.resume(tmp_path)
    loaded = resumed.ppo.optimizer.state_dict()
    assert loaded["state"].keys() == saved["state"].keys()
    for index, param_state in saved["state"].items():
        for key, value in param_state.items():
            torch.testing.assert_close(loaded["state"][index][key], value, rtol=0, atol=0)
    resumed.learn(1, save_interval=0)
    resumed.close()
    assert resumed.iteration == 3
    expected = {k: v for k, v in uninterrupted.actor_critic.state_dict().items()}
    for name, value in resumed.actor_critic.state_dict().items():
        torch.testing.assert_close(value, expected[name], rtol=1e-6, atol=1e-7, msg=name)


@pytest.mark.parametrize("device", [CUDA])
def test_fused_optimizer_is_fused_on_cuda_and_loads_default_state(tmp_path, device):
    fused = _runner(device, fused_optimizer=True)
    assert fused.ppo.optimizer.defaults["fused"] is True
    plain = _runner(device, log_dir=tmp_path)
    plain.learn(2, save_interval=0)
    plain.close()
    fused_resumed = _runner(device, log_dir=tmp_path, fused_optimizer=True)
    fused_resumed.resume(tmp_path)
    for param_state in fused_resumed.ppo.optimizer.state_dict()["state"].values():
        assert param_state["step"].device.type == "cuda" and param_state["step"].dtype == torch.float32
        assert float(param_state["step"]) == 2 * 2 * 2  # iterations x epochs x minibatches
    fused_resumed.learn(1, save_interval=0)
    assert all(torch.isfinite(v).all() for v in fused_resumed.actor_critic.state_dict().values())
    # and back: the fused run's checkpoint into the default optimizer
    fused_resumed.save(tmp_path / "fused.pt")
    back = _runner(device)
    back.load(tmp_path / "fused.pt")
    back.learn(1, save_interval=0)
    assert back.iteration == 4


def test_make_optimizer_kinds():
    params = [torch.nn.Parameter(torch.zeros(3))]
    assert make_optimizer(params, 1e-3).defaults["foreach"] is None
    assert make_optimizer(params, 1e-3, fused=True).defaults["foreach"] is True
    assert make_optimizer(params, 1e-3, fused=True).param_groups[0]["lr"] == 1e-3


# ----------------------------------------------------------------------------------------------- TF32
def test_tf32_on_cpu_changes_nothing():
    flag = torch.backends.cuda.matmul.allow_tf32
    precision = torch.get_float32_matmul_precision()
    plain = _runner()
    plain.learn(2, save_interval=0)
    tf32 = _runner(tf32=True)
    assert torch.backends.cuda.matmul.allow_tf32 == flag
    assert torch.get_float32_matmul_precision() == precision
    tf32.learn(2, save_interval=0)
    _assert_identical(_state(tf32), _state(plain))


@pytest.mark.parametrize("device", [CUDA])
def test_tf32_flag_follows_the_config_on_cuda(device):
    flag = torch.backends.cuda.matmul.allow_tf32
    try:
        _runner(device, tf32=True)
        assert torch.backends.cuda.matmul.allow_tf32 is True
        _runner(device)
        assert torch.backends.cuda.matmul.allow_tf32 is False
    finally:
        torch.backends.cuda.matmul.allow_tf32 = flag


# ------------------------------------------------------------------------------------- graph rollout
def test_sampling_draws_what_torch_normal_draws():
    """act() samples μ + σ·ε without torch.normal's host check: the same actions as Normal.sample for the
    same generator state, and the distribution's own log-probability of them."""
    torch.manual_seed(0)
    policy = ActorCritic(5, 4, [16], [16], init_noise_std=0.4)
    with torch.no_grad():
        policy.log_std.copy_(torch.tensor([-1.0, 0.0, 0.5, -0.2]))
    obs = torch.randn(37, 5)
    dist = policy.distribution(obs)
    torch.manual_seed(11)
    expected = dist.sample()
    torch.manual_seed(11)
    actions, log_probs, mean, std = policy.act(obs)
    torch.testing.assert_close(actions, expected, rtol=0, atol=0)
    torch.testing.assert_close(log_probs, dist.log_prob(expected).sum(-1), rtol=0, atol=0)
    torch.testing.assert_close(mean, dist.mean, rtol=0, atol=0)
    torch.testing.assert_close(std, dist.stddev, rtol=0, atol=0)


def test_accumulate_moments_is_the_normalizers_arithmetic():
    torch.manual_seed(1)
    normalizer = EmpiricalNormalizer(6)
    moments = (torch.zeros((), dtype=torch.float64), torch.zeros(6, dtype=torch.float64),
               torch.zeros(6, dtype=torch.float64))
    storages = [t.data_ptr() for t in moments]
    count = torch.full((), 10.0, dtype=torch.float64)
    for step in range(5):
        obs = torch.randn(10, 6) * (step + 1) + step
        normalizer.accumulate(obs)
        accumulate_moments(moments, obs, count)
    assert [t.data_ptr() for t in moments] == storages  # in place
    for name, got, expected in zip(("count", "mean", "m2"), moments,
                                   (normalizer._pending_count, normalizer._pending_mean, normalizer._pending_m2)):
        torch.testing.assert_close(got, expected, rtol=0, atol=0, msg=name)


def test_graph_rollout_on_cpu_falls_back_to_the_same_run():
    runner_module._WARNED.clear()
    eager = _runner()
    eager.learn(3, save_interval=0)
    with pytest.warns(UserWarning, match="graph_rollout.*eagerly"):
        graphed = _runner(graph_rollout=True)
        graphed.learn(1, save_interval=0)
    assert graphed._rollout_graph is None and graphed._graph_unavailable
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once only
        graphed.learn(2, save_interval=0)
    _assert_identical(_state(graphed), _state(eager))
    assert graphed.last_metrics["reward/step_mean"] == eager.last_metrics["reward/step_mean"]


def test_graph_rollout_without_normalizer_cpu():
    eager = _runner(normalize_observations=False)
    eager.learn(2, save_interval=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        graphed = _runner(normalize_observations=False, graph_rollout=True)
        graphed.learn(2, save_interval=0)
    _assert_identical(_state(graphed), _state(eager))


def _graph_runner(device, num_envs=64):
    runner = _runner(device, num_envs=num_envs, graph_rollout=True)
    runner.learn(1, save_interval=0)  # statistics and weights away from their initial values
    assert runner._rollout_graph is not None, "capture fell back to eager"
    return runner


@pytest.mark.parametrize("device", [CUDA])
def test_graph_step_equals_eager_step(device):
    runner = _graph_runner(device)
    obs = torch.randn(64, runner.num_obs, device=device) * 2.0 + 0.5
    with torch.no_grad():
        step = runner._graphed_step(obs)
        assert step is runner._rollout_graph  # not recaptured: nothing it reads was replaced
        rng = torch.cuda.get_rng_state(device)
        graphed = [t.clone() for t in step(obs)]
        graphed_moments = [t.clone() for t in runner._moments]
        torch.cuda.set_rng_state(rng, device)
        runner.normalizer._reset_pending()
        eager = runner._policy_step(obs)
    names = ("obs_norm", "actions", "log_probs", "values", "mean", "std")
    for name in ("obs_norm", "values", "mean", "std"):
        i = names.index(name)
        torch.testing.assert_close(graphed[i], eager[i], rtol=0, atol=0, msg=name)
    for got, expected in zip(graphed_moments, (runner.normalizer._pending_count, runner.normalizer._pending_mean,
                                               runner.normalizer._pending_m2)):
        torch.testing.assert_close(got, expected, rtol=0, atol=0)
    # Same generator state: the replay draws what torch.normal draws eagerly.
    for name in ("actions", "log_probs"):
        i = names.index(name)
        torch.testing.assert_close(graphed[i], eager[i], rtol=0, atol=0, msg=name)


@pytest.mark.parametrize("device", [CUDA])
def test_graph_replays_draw_fresh_samples_of_the_policy(device):
    runner = _graph_runner(device, num_envs=4096)
    obs = torch.randn(4096, runner.num_obs, device=device)
    with torch.no_grad():
        step = runner._graphed_step(obs)
        draws = []
        for _ in range(50):
            _, actions, _, _, mean, std = step(obs)
            draws.append(((actions - mean) / std).clone())
    z = torch.stack(draws)  # (50, 4096, 1): standardized samples, N(0, 1) if the sampling is right
    assert not torch.equal(z[0], z[1])  # fresh noise every replay
    assert abs(float(z.mean())) < 0.01  # 204800 samples: the standard error is 0.0022
    assert abs(float(z.std()) - 1.0) < 0.01
    assert abs(float(z.mean(0).std()) - 50 ** -0.5) < 0.02  # replays are independent


@pytest.mark.parametrize("device", [CUDA])
def test_graph_replay_sees_optimizer_steps_and_recaptures_replaced_tensors(device):
    runner = _graph_runner(device)
    obs = torch.randn(64, runner.num_obs, device=device)
    with torch.no_grad():
        step = runner._graphed_step(obs)
        before = step(obs)[4].clone()
    runner.learn(1, save_interval=0)  # PPO update: Adam steps the parameters in place
    with torch.no_grad():
        assert runner._graphed_step(obs) is step
        after = step(obs)[4].clone()
        expected = runner.actor_critic.actor(runner.normalizer(obs))
    assert not torch.equal(after, before)
    torch.testing.assert_close(after, expected, rtol=0, atol=0)

    # A replaced parameter tensor (not an in-place update) is noticed and the step is captured again.
    runner.actor_critic.log_std = torch.nn.Parameter(runner.actor_critic.log_std.detach() + 1.0)
    with torch.no_grad():
        recaptured = runner._graphed_step(obs)
        assert recaptured is not step
        std = recaptured(obs)[5]
    torch.testing.assert_close(std[0], runner.actor_critic.log_std.exp(), rtol=0, atol=0)


@pytest.mark.parametrize("device", [CUDA])
def test_graph_rollout_training_matches_eager_on_cuda(device, tmp_path):
    eager = _runner(device, num_envs=64)
    eager.learn(3, save_interval=0)
    graphed = _runner(device, num_envs=64, log_dir=tmp_path, graph_rollout=True)
    graphed.learn(3, save_interval=1)
    assert graphed._rollout_graph is not None
    _assert_identical(_state(graphed), _state(eager))
    # load() drops the graph; the next rollout captures a new one
    graphed.load(Path(tmp_path) / "checkpoints" / "model_2.pt")
    assert graphed._rollout_graph is None
    graphed.learn(1, save_interval=0)
    assert graphed._rollout_graph is not None
    _assert_identical(_state(graphed), _state(eager))


# --------------------------------------------------------------------------------------------- config
@pytest.mark.parametrize("name", LEVERS)
def test_lever_fields_accept_booleans_only(name):
    from shapeverse_warp.validation import RULES

    for value in (True, False):
        PPOConfig(**{name: value}).validate()
        RULES["ppo"][name](f"ppo.{name}", value)
    for value in (1, "true", None):
        with pytest.raises(ConfigError, match=f"ppo.{name}"):
            PPOConfig(**{name: value}).validate()
        with pytest.raises(ConfigError, match=f"ppo.{name}"):
            RULES["ppo"][name](f"ppo.{name}", value)


def test_lever_fields_compose_from_hydra():
    from hydra import compose, initialize_config_dir

    from shapeverse_warp.config import register, run_settings
    from shapeverse_warp.validation import validate_config

    conf = Path(__file__).resolve().parents[1] / "conf"
    register()
    with initialize_config_dir(config_dir=str(conf), version_base=None):
        default = compose(config_name="config", overrides=["train.device=cpu"])
        switched = compose(config_name="config", overrides=["train.device=cpu"]
                           + [f"ppo.{name}=true" for name in LEVERS])
    validate_config(switched)
    assert [getattr(run_settings(default).ppo, name) for name in LEVERS] == [False, False, False]
    assert [getattr(run_settings(switched).ppo, name) for name in LEVERS] == [True, True, True]
