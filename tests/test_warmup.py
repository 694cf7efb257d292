"""The start-up warm-up (``sim/warmup.py``, ``ImitationEnv.warm_up``, ``sim.compile_workers``): it changes no
result, it loads what the first steps launch, and it refuses a bad setting by name."""

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

from shapeverse_warp.env.factory import make_env
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.settings import EnvConfig, SimConfig
from shapeverse_warp.sim.warmup import compile_workers, dry_run, load_parallel

ROOT = Path(__file__).resolve().parents[1]


@wp.kernel
def _write_kernel(out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = 7.0


def test_dry_run_records_and_writes_nothing():
    old = wp.full(4, 1.0, dtype=float, device="cpu")
    source = wp.full(4, 3.0, dtype=float, device="cpu")
    record = []
    with dry_run(record):
        wp.launch(_write_kernel, dim=4, outputs=[old], device="cpu")
        wp.copy(old, source)
        old.zero_()
        old.fill_(5.0)
        old.assign(np.full(4, 9.0, dtype=np.float32))
        new = wp.zeros(4, dtype=float, device="cpu")  # allocated inside: initialised as usual
        new.fill_(2.0)
    np.testing.assert_array_equal(old.numpy(), np.ones(4))
    np.testing.assert_array_equal(new.numpy(), np.full(4, 2.0))
    assert [(m, str(d)) for m, d, _ in record] == [(_write_kernel.module, "cpu")]
    assert load_parallel(record, 2) == 1
    wp.launch(_write_kernel, dim=4, outputs=[old], device="cpu")  # patches undone
    np.testing.assert_array_equal(old.numpy(), np.full(4, 7.0))


def test_compile_workers_setting(monkeypatch):
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    assert compile_workers(None) == max(os.cpu_count() or 1, 1)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", str(2 * (os.cpu_count() or 1)))
    assert compile_workers(None) == 1  # the host's cores shared among its ranks
    assert compile_workers(0) == 1 and compile_workers(1) == 1 and compile_workers(3) == 3
    for bad in (-1, 2.5, True, "4"):
        with pytest.raises(ConfigError, match="sim.compile_workers"):
            compile_workers(bad)
    with pytest.raises(ConfigError, match="sim.compile_workers"):
        make_env(["base"], "walk", EnvConfig(num_envs=1), sim_cfg=SimConfig(compile_workers=-2), device="cpu")


def _run(env, frames, start=0):
    out = []
    for k in range(start, start + frames):
        actions = torch.full((env.num_envs, env.num_actions), 0.05 * ((k % 5) - 2), device=env.device)
        obs, rewards, dones, _ = env.step(actions)
        out.append((obs.clone(), rewards.clone(), dones.clone()))
    return out


def test_warm_up_changes_no_result():
    """Warm-up on (at the build, and again mid-run on a stepped env) and off: the same observations, rewards and
    dones, bit for bit."""
    cfg = EnvConfig(num_envs=2, seed=3)
    on = make_env(["base", "large_2"], "walk", cfg, sim_cfg=SimConfig(compile_workers=2), device="cpu")
    off = make_env(["base", "large_2"], "walk", EnvConfig(num_envs=2, seed=3), sim_cfg=SimConfig(compile_workers=0),
                   device="cpu")
    assert on.warm_up_report["warm_up"]["modules"] > 0
    assert "skipped" in off.warm_up_report["warm_up"]
    assert torch.equal(on.reset(), off.reset())
    first_on, first_off = _run(on, 3), _run(off, 3)
    report = on.warm_up(2)  # mid-run: a reset and a step run dry, the state stepped so far untouched
    assert report["modules"] > 0
    second_on, second_off = _run(on, 3, start=3), _run(off, 3, start=3)
    for a, b in zip(first_on + second_on, first_off + second_off, strict=True):
        for x, y in zip(a, b, strict=True):
            assert torch.equal(x, y)


def _device_arrays(env) -> dict:
    """Every Warp array the env, its worlds, its state pair, its control and MuJoCo-Warp's model and data hold,
    as the bytes of a host copy, by name."""
    out = {}
    owners = {"env": env, "state": env.state, "state_next": env.state_next, "control": env.control,
              "character": env.character, "mjw_data": env.sim.solver.mjw_data, "mjw_model": env.sim.solver.mjw_model,
              "model": env.sim.model}
    for owner, obj in owners.items():
        for name, value in vars(obj).items():
            if isinstance(value, wp.array) and value.size > 0:
                out[f"{owner}.{name}"] = value.numpy().tobytes()
    return out


def test_dry_run_leaves_the_env_untouched(device):
    """Mid-run, the warm-up's dry reset and step write none of the env's, the state's, the control's or the
    solver's arrays (exact on any device: nothing is computed) and leave the solver's step count."""
    env = make_env(["base", "large_2"], "walk", EnvConfig(num_envs=2, seed=1), sim_cfg=SimConfig(compile_workers=0),
                   device=device)
    env.reset()
    _run(env, 2)
    before, steps = _device_arrays(env), env.sim.solver._step
    assert len(before) > 50
    report = env.warm_up(2)
    assert report["modules"] > 0
    after = _device_arrays(env)
    assert sorted(after) == sorted(before)
    changed = [name for name in before if before[name] != after[name]]
    assert changed == [] and env.sim.solver._step == steps


CHILD = textwrap.dedent("""
    import torch
    from shapeverse_warp.env.factory import make_env
    from shapeverse_warp.settings import EnvConfig, SimConfig
    env = make_env(["base"], "walk", EnvConfig(num_envs=1, seed=0), sim_cfg=SimConfig(compile_workers=2),
                   device="cpu")
    print("WARMED", flush=True)
    env.reset()
    env.step(torch.zeros(env.num_envs, env.num_actions))
    print("STEPPED", flush=True)
""")


@pytest.mark.slow
def test_warm_up_loads_what_the_first_step_compiles(tmp_path):
    """With an empty kernel cache, no module is compiled after the env is built (warm-up on): the prefetch and
    the dry reset and step reached every module the first reset and step launch (a whole cold start: 40-90 s
    on a 2-core CPU)."""
    run = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, cwd=ROOT, timeout=1200,
                         env={**os.environ, "WARP_CACHE_PATH": str(tmp_path / "cache")})
    text = run.stdout + run.stderr
    assert run.returncode == 0 and "STEPPED" in text, text[-3000:]
    compiled = re.compile(r"Module (\S+) \S+ load on device '[^']+' took [0-9.]+ ms\s+\(compiled\)")
    before, after = text.split("WARMED", 1)
    assert len(compiled.findall(before)) > 40, json.dumps(compiled.findall(before))
    assert compiled.findall(after) == []


def test_an_occupancy_query_in_a_dry_run_is_recorded_not_raised(monkeypatch):
    """On CUDA, ``wp.get_suggested_block_size`` loads the kernel's module (MuJoCo-Warp's broadphase asks before
    it launches); inside a dry run that load is deferred. The query must then record the module and answer a
    block size, not let the deferral escape (it did: every CUDA start with compile workers failed). The CUDA
    query is stood in for by one that loads the module as Warp's does; the load itself is the real patched
    one."""
    from warp._src import context

    from shapeverse_warp.sim import warmup

    def cuda_like_query(kernel, device=None):
        kernel.module.load(wp.get_device(device))  # what the occupancy API does first on a CUDA device
        return (768, 132)

    monkeypatch.setattr(context, "get_suggested_block_size", cuda_like_query)
    record = []
    with dry_run(record):
        block, grid = wp.get_suggested_block_size(_write_kernel, "cpu")
        assert (block, grid) == (warmup.DRY_BLOCK_SIZE, 1)
        assert context.get_suggested_block_size(_write_kernel, "cpu") == (warmup.DRY_BLOCK_SIZE, 1)
    assert [m for m, _, _ in record] == [_write_kernel.module, _write_kernel.module]
    assert context.get_suggested_block_size is cuda_like_query  # restored
    assert wp.get_suggested_block_size(_write_kernel, "cpu") == (1, 1)  # Warp's own, for the CPU
