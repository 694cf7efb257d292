"""Data-parallel PPO with torch.distributed on the CPU (gloo), two ranks launched by torchrun.

Run as a script by torchrun (``worker``), and as a test that launches it and checks its outputs.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from shapeverse_warp.rl.ppo import PPOConfig

TINY = dict(num_steps_per_env=8, num_learning_epochs=2, num_mini_batches=2, actor_hidden_dims=[16],
            critic_hidden_dims=[16], init_noise_std=0.5)


def _normalizer_batch(rank: int) -> np.ndarray:
    # Different sizes and distributions per rank so the merge has to weight by counts.
    generator = np.random.default_rng(100 + rank)
    return generator.normal(loc=2.0 * rank - 1.0, scale=1.0 + rank, size=(20 + 13 * rank, 3)).astype(np.float32)


def worker(out_dir: Path) -> None:
    from toy_env import ToyPointMassEnv

    from shapeverse_warp.rl.distributed import init_distributed, shutdown_distributed
    from shapeverse_warp.rl.normalizer import EmpiricalNormalizer
    from shapeverse_warp.rl.runner import OnPolicyRunner

    torch.set_num_threads(1)
    ctx = init_distributed("cpu")
    assert ctx.backend == "gloo" and ctx.world_size == 2

    normalizer = EmpiricalNormalizer(3)
    normalizer.update(torch.from_numpy(_normalizer_batch(ctx.rank)), ctx)

    # Each rank its own envs (other seed) and its own init seed (seed + rank) before the broadcast.
    env = ToyPointMassEnv(8, seed=10 + ctx.rank)
    runner = OnPolicyRunner(env, PPOConfig(**TINY), log_dir=out_dir / "run", seed=0, distributed=ctx,
                            progress_bar=False)
    initial = {k: v.clone() for k, v in runner.actor_critic.state_dict().items()}
    first_obs = env.reset().clone()
    runner._obs = first_obs
    runner.learn(2, save_interval=0)
    torch.save({"initial": initial, "final": runner.actor_critic.state_dict(),
                "normalizer_mean": runner.normalizer.mean, "normalizer_var": runner.normalizer.var,
                "lr": runner.ppo.learning_rate, "first_obs": first_obs,
                "test_normalizer": normalizer.state_dict()}, out_dir / f"rank{ctx.rank}.pt")
    shutdown_distributed()


def test_two_ranks_stay_identical_and_resume_on_one(tmp_path):
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
               str(Path(__file__).resolve()), str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(2)]

    # The ranks saw different observations, yet hold identical parameters (broadcast + averaged gradients).
    assert not torch.equal(ranks[0]["first_obs"], ranks[1]["first_obs"])
    for name, value in ranks[0]["final"].items():
        torch.testing.assert_close(ranks[1]["final"][name], value, rtol=0, atol=0, msg=name)
        torch.testing.assert_close(ranks[1]["initial"][name], ranks[0]["initial"][name], rtol=0, atol=0)
    assert any(not torch.equal(ranks[0]["final"][k], ranks[0]["initial"][k]) for k in ranks[0]["final"])
    assert ranks[0]["lr"] == ranks[1]["lr"]
    torch.testing.assert_close(ranks[0]["normalizer_var"], ranks[1]["normalizer_var"], rtol=0, atol=0)

    # Normalizer merged across ranks equals NumPy's statistics of the union of both ranks' batches.
    union = np.concatenate([_normalizer_batch(0), _normalizer_batch(1)]).astype(np.float64)
    for rank in ranks:
        np.testing.assert_allclose(rank["test_normalizer"]["mean"].numpy(), union.mean(0), rtol=1e-10)
        np.testing.assert_allclose(rank["test_normalizer"]["var"].numpy(), union.var(0), rtol=1e-10)
        assert float(rank["test_normalizer"]["count"]) == len(union)

    # Only rank 0 wrote files; the 2-rank checkpoint resumes in a single process.
    from toy_env import ToyPointMassEnv

    from shapeverse_warp.rl.runner import OnPolicyRunner

    run_dir = tmp_path / "run"
    assert (run_dir / "checkpoints" / "latest").read_text().strip() == "model_2.pt"
    runner = OnPolicyRunner(ToyPointMassEnv(8, seed=10), PPOConfig(**TINY), log_dir=run_dir, seed=0,
                            progress_bar=False)
    runner.resume(run_dir)
    assert runner.iteration == 2
    for name, value in runner.actor_critic.state_dict().items():
        torch.testing.assert_close(value, ranks[0]["final"][name], rtol=0, atol=0)
    runner.learn(1, save_interval=0)
    runner.close()
    assert runner.iteration == 3
    assert (run_dir / "checkpoints" / "latest").read_text().strip() == "model_3.pt"


if __name__ == "__main__":
    worker(Path(sys.argv[1]))


def test_torchrun_main_job_two_ranks(tmp_path):
    """`torchrun --nproc_per_node=2 train.py ... train.distributed=true` on the CPU (gloo): both ranks train,
    rank 0 alone writes the checkpoints and the log, and the checkpoint records two ranks."""
    root = Path(__file__).resolve().parents[1]
    run_dir = tmp_path / "ddp"
    result = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "train.py", "+experiment=population",
         "train.distributed=true", "train.device=cpu", "train.num_envs=2", "train.max_iterations=2",
         "ppo.num_steps_per_env=8", "train.evaluate_at_end=false", "train.progress_bar=false",
         f"hydra.run.dir={run_dir}"],
        cwd=root, capture_output=True, text=True, timeout=900,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("training finished") == 1
    rows = (run_dir / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2"]
    checkpoint = torch.load(run_dir / "checkpoints" / "model_2.pt", weights_only=True)
    assert checkpoint["world_size"] == 2
