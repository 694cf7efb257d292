"""``ToyPointMassEnv``: the Warp toy task (tests/toy_point_mass.py) behind the VecEnv protocol, a
small, fast task the PPO, runner and distributed tests learn.

Every tensor it returns is a zero-copy torch view (``wp.to_torch``) of a Warp array; the state is double
buffered (the kernel reads one set and writes the other). Reset positions and targets are drawn on the torch
side from the env's own ``torch.Generator`` (uniform in [−1, 1] m), which is part of ``state_dict`` so a
checkpointed run resumes exactly.
"""

from __future__ import annotations

import torch
import toy_point_mass as kernels
import warp as wp

from shapeverse_warp.errors import CheckpointError


class ToyPointMassEnv:
    """A batch of 1-D point masses reaching random targets.

    Args:
        num_envs: number of envs.
        device: torch/Warp device ("cpu", "cuda:0").
        seed: seed of the reset sampler.
        max_episode_length: steps per episode before the time-out.
        time_step: policy step [s].
        mass: [kg].
        damping: linear velocity damping [1/s].
        force_limit: force of a unit action [N] (actions are clipped to [−1, 1]).
        position_limit: |x| beyond which the episode terminates [m].
        reward_scale: length scale of the reward exp(−|x − target| / scale) [m].
    """

    def __init__(self, num_envs: int, device: str | torch.device = "cpu", seed: int = 0,
                 max_episode_length: int = 100, time_step: float = 0.05, mass: float = 1.0,
                 damping: float = 0.5, force_limit: float = 4.0, position_limit: float = 3.0,
                 reward_scale: float = 0.25):
        self.num_envs = int(num_envs)
        self.num_obs = kernels.OBS_SIZE
        self.num_actions = 1
        self.device = torch.device(device)
        self.max_episode_length = int(max_episode_length)
        self.time_step = float(time_step)
        self.mass = float(mass)
        self.damping = float(damping)
        self.force_limit = float(force_limit)
        self.position_limit = float(position_limit)
        self.reward_scale = float(reward_scale)
        self._wp_device = wp.get_device(str(self.device) if self.device.type == "cpu" else
                                        f"cuda:{self.device.index or 0}")

        n = self.num_envs

        def array(dtype, shape=(n,)):
            return wp.zeros(shape, dtype=dtype, device=self._wp_device)

        # Two buffers per state field: the kernel reads ``_state[self._current]`` and writes the other.
        self._state = [{"position": array(float), "velocity": array(float), "target": array(float),
                        "episode_step": array(int)} for _ in range(2)]
        self._current = 0
        self._action = array(float)
        self._reset_position = array(float)
        self._reset_target = array(float)
        self._obs = array(float, (n, self.num_obs))
        self._final_obs = array(float, (n, self.num_obs))
        self._reward = array(float)
        self._done = array(wp.bool)
        self._time_out = array(wp.bool)

        self._action_t = wp.to_torch(self._action)
        self._reset_position_t = wp.to_torch(self._reset_position)
        self._reset_target_t = wp.to_torch(self._reset_target)
        self._obs_t = wp.to_torch(self._obs)
        self._final_obs_t = wp.to_torch(self._final_obs)
        self._reward_t = wp.to_torch(self._reward)
        self._done_t = wp.to_torch(self._done)
        self._time_out_t = wp.to_torch(self._time_out)
        self._generator = torch.Generator(device=self.device)
        self._generator.manual_seed(int(seed))

    def _stream(self):
        return wp.stream_from_torch(self.device) if self.device.type == "cuda" else None

    def _sample_resets(self) -> None:
        self._reset_position_t.uniform_(-1.0, 1.0, generator=self._generator)
        self._reset_target_t.uniform_(-1.0, 1.0, generator=self._generator)

    def reset(self) -> torch.Tensor:
        """Resets every env; returns the observations (num_envs, 3) = (x, v, target)."""
        self._sample_resets()
        state = self._state[self._current]
        wp.launch(kernels.toy_point_mass_reset, dim=self.num_envs,
                  inputs=[self._reset_position, self._reset_target],
                  outputs=[state["position"], state["velocity"], state["target"], state["episode_step"],
                           self._obs],
                  device=self._wp_device, stream=self._stream())
        return self._obs_t

    def get_observations(self) -> torch.Tensor:
        """The current observations (num_envs, 3)."""
        return self._obs_t

    def step(self, actions: torch.Tensor):
        """Applies force actions (num_envs, 1); see :class:`shapeverse_warp.rl.vec_env.VecEnv`."""
        self._action_t.copy_(actions.reshape(self.num_envs))
        self._sample_resets()
        state_in = self._state[self._current]
        state_out = self._state[1 - self._current]
        wp.launch(kernels.toy_point_mass_step, dim=self.num_envs,
                  inputs=[self.time_step, self.mass, self.damping, self.force_limit, self.position_limit,
                          self.reward_scale, self.max_episode_length,
                          state_in["position"], state_in["velocity"], state_in["target"],
                          state_in["episode_step"], self._action, self._reset_position, self._reset_target],
                  outputs=[state_out["position"], state_out["velocity"], state_out["target"],
                           state_out["episode_step"], self._obs, self._final_obs, self._reward, self._done,
                           self._time_out],
                  device=self._wp_device, stream=self._stream())
        self._current = 1 - self._current
        terminated = self._done_t & ~self._time_out_t
        extras = {
            "time_outs": self._time_out_t,
            "final_obs": self._final_obs_t,
            "log": {
                "reward/position": self._reward_t.mean(),
                "termination/out_of_bounds": terminated.float().mean(),
                "termination/time_out": self._time_out_t.float().mean(),
            },
        }
        return self._obs_t, self._reward_t, self._done_t, extras

    def state_dict(self) -> dict:
        """Full state: per-env position, velocity, target, step, observations and the reset generator."""
        state = self._state[self._current]
        return {
            "num_envs": self.num_envs,
            **{name: wp.to_torch(array).detach().cpu().clone() for name, array in state.items()},
            "obs": self._obs_t.detach().cpu().clone(),
            "generator": self._generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restores a ``state_dict``; raises CheckpointError when the env count differs."""
        if int(state.get("num_envs", -1)) != self.num_envs:
            raise CheckpointError(f"ToyPointMassEnv state: num_envs {state.get('num_envs')} does not match "
                                  f"this env's {self.num_envs}")
        current = self._state[self._current]
        for name, array in current.items():
            wp.to_torch(array).copy_(state[name].to(self.device))
        self._obs_t.copy_(state["obs"].to(self.device))
        self._generator.set_state(state["generator"])
