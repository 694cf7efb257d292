"""`ImitationEnv`: a population of shape-varied characters imitating clips of a motion library, behind the
VecEnv seam.

This module holds the order of the step; what each part computes lives in its own room: the reward in
``env/reward.py``, the observation in ``env/observation.py``, the termination in ``env/termination.py`` (their
kernels in ``kernels/reward.py``, ``observation.py``, ``termination.py``), the reset and timing bookkeeping in
``kernels/reset.py`` and ``kernels/timing.py``, the physics in ``sim/world.py``. Every number is computed by a
kernel on the simulation device; torch sees zero-copy views of the Warp arrays. One ``step`` is, in order (all
launches, no host synchronisation, captured in one graph when possible):

1. actions -> clipped, scaled PD offsets per body (the env's ``PDControl``);
2. reference at t + dt (kept from the end of the previous step) -> PD targets (``set_reference``);
3. substeps (PD torques every substep, solver) from ``state`` into ``state_next``, copied back into
   ``state`` (the env owns the state pair, the ``CharacterState`` and the one graph);  4. clip time += dt;
5. the step's one read-back of every env into ``character``;  6. reward terms;  7. termination;
8. reference at the next frame and at every future frame of ``env.future_frames`` (the step's one evaluation
   of every env) -> the step's one observation of every env, kept as the final observation (before reset, for
   time-out bootstrapping); invalid envs' reward and final observation zeroed;
9. reset of done envs in a clip of the library (drawn by weight, or fixed per env) at a random phase of it
   (reference state initialization), state written;
10. for the reset envs only (masked): read-back, reference at the next and future frames, observation (the
    other envs keep step 8's).
"""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from shapeverse_warp.body import skeleton
from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.strength import relative_strength
from shapeverse_warp.env.observation import Observation, shape_features, shape_state
from shapeverse_warp.env.reward import REWARD_COLUMN, REWARD_TERMS, Reward, theta_of
from shapeverse_warp.env.termination import TERMINATION_CAUSES, Termination
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.kernels import action as kaction
from shapeverse_warp.kernels import reset as kreset
from shapeverse_warp.kernels import timing as ktiming
from shapeverse_warp.motion.clip import MotionClip
from shapeverse_warp.motion.library import MotionLibrary
from shapeverse_warp.motion.retarget import ReferenceMotion, ReferenceState
from shapeverse_warp.motion.stride import stride_exponent
from shapeverse_warp.settings import ControlConfig, EnvConfig, RewardConfig, SimConfig
from shapeverse_warp.sim.graph import FrameGraph
from shapeverse_warp.sim.world import CharacterWorlds
from shapeverse_warp.validation import future_frames as check_future_frames
from shapeverse_warp.validation import timing as check_timing

__all__ = ["REWARD_COLUMN", "REWARD_TERMS", "TERMINATION_CAUSES", "EnvConfig", "ImitationEnv", "RewardConfig",
           "shape_features", "shape_state", "theta_of"]


class ImitationEnv:
    """Batched imitation environment (rsl_rl-shaped VecEnv).

    Args:
        bodies: one body per env (``bodies.count == env_cfg.num_envs``).
        clip: the reference motion on the canonical skeleton, or a list of them (a motion library: each env
            tracks one clip per episode, drawn at reset with ``clip_weights``, or fixed by :meth:`set_clips`).
        env_cfg, reward_cfg, sim_cfg, control_cfg: settings.
        base_betas: β of the base body B (θ = 0 there).
        base_subtree_mass: m_J of the base body [kg], (B,), for gain scaling.
        base_body: the base body as a one-body BodyBatch (the ``need`` θ's strength reference; default: the
            ``base`` preset).
        shape_mean, shape_std: population statistics of :func:`shape_features`, (2B,).
        device: Warp device ("cpu", "cuda:0").
        clip_weights: relative sampling weight per clip (None: equal).

    Attributes:
        sim: the ``CharacterWorlds`` (model and solver); ``state``, ``state_next``, ``control``: the env's own.
        character: the ``CharacterState`` the task reads (read back once per step, then for reset envs).
        reward, observation, termination: the task's rooms (``env/reward.py``, ``observation.py``,
            ``termination.py``): parameters and launches.
        obs, final_obs (N, num_obs), rewards (N,), reward_terms (N, len(REWARD_TERMS)), done, time_out, cause
            (N,): the step's outputs (Warp arrays; ``*_t``: their torch views).
        final_body_pos, final_body_quat, final_local_q, final_local_ang_vel, final_ref_body_pos,
            final_ref_body_quat: the state reached and its reference, before any reset (evaluation records them).
    """

    def __init__(self, bodies: BodyBatch, clip: MotionClip, env_cfg: EnvConfig, reward_cfg: RewardConfig,
                 sim_cfg: SimConfig, control_cfg: ControlConfig, base_betas: np.ndarray,
                 base_subtree_mass: np.ndarray, shape_mean: np.ndarray, shape_std: np.ndarray, device=None,
                 base_body: BodyBatch | None = None, clip_weights=None):
        reward_cfg.validate()
        if env_cfg.num_envs < 1:
            raise ConfigError(f"env.num_envs: must be >= 1, got {env_cfg.num_envs}")
        if bodies.count != env_cfg.num_envs:
            raise ConfigError(f"env.num_envs is {env_cfg.num_envs} but {bodies.count} bodies were given")
        check_future_frames("env.future_frames", list(env_cfg.future_frames))
        check_timing(env_cfg)
        self.cfg = env_cfg
        self.reward_cfg = reward_cfg
        self.wp_device = wp.get_device(device)
        self.device = torch.device(str(self.wp_device))
        self.num_envs = env_cfg.num_envs
        self.max_episode_length = env_cfg.max_episode_length
        self.clips = list(clip) if isinstance(clip, (list, tuple)) else [clip]
        self.clip = self.clips[0]
        self.clip_weights = clip_weights
        self.base_betas = np.asarray(base_betas, dtype=np.float64)
        self.base_subtree_mass = np.asarray(base_subtree_mass, dtype=np.float64)
        if base_body is None:
            from shapeverse_warp.body.select import resolve_bodies

            base_body = resolve_bodies(["base"])
        self.base_body = base_body
        self.shape_mean = np.asarray(shape_mean, dtype=np.float64)
        self.shape_std = np.maximum(np.asarray(shape_std, dtype=np.float64), 1e-6)

        self.sim = CharacterWorlds(bodies, sim_cfg, control_cfg, device=self.wp_device,
                                   base_subtree_mass=self.base_subtree_mass)
        # The env owns the simulation state (a pair: a frame steps state -> state_next and copies the result
        # back, so a captured graph sees the same arrays every replay), the control and the canonical per-body
        # state the task reads.
        self.state = self.sim.state()
        self.state_next = self.sim.state()
        self.control = self.sim.control()
        self.character = self.sim.character_state()
        self.frame_dt = self.sim.frame_dt
        types = self.sim.joint_types_np
        self.free_timing = env_cfg.timing == "free"
        # The stride pace (``env.pace: stride``): the reference's stride follows ρ too (motion/stride.py).
        self.stride_pace = self.free_timing and env_cfg.pace == "stride"
        self._stride_exponent = stride_exponent(env_cfg.step_length_exponent)
        self._setup_actions(types, control_cfg)
        body_count = skeleton.BODY_COUNT
        self.future_frames = tuple(int(k) for k in env_cfg.future_frames)

        dev = self.wp_device
        n = self.num_envs
        self.observation = Observation(n, body_count, bool(env_cfg.observe_theta), self.future_frames, dev)
        self.shape_size = self.observation.shape_size
        self.num_obs = self.observation.size
        self.reward = Reward(reward_cfg, n, self.control.torque_limit, dev)
        self.termination = Termination(env_cfg, n, dev)
        self.obs = wp.zeros((n, self.num_obs), dtype=float, device=dev)
        self.final_obs = wp.zeros((n, self.num_obs), dtype=float, device=dev)
        self.actions = wp.zeros((n, self.num_actions), dtype=float, device=dev)
        self.rewards = wp.zeros(n, dtype=float, device=dev)
        self.reward_terms = wp.zeros((n, len(REWARD_TERMS)), dtype=float, device=dev)
        self.done = wp.zeros(n, dtype=int, device=dev)
        self.time_out = wp.zeros(n, dtype=int, device=dev)
        self.cause = wp.zeros(n, dtype=int, device=dev)
        self.ref_time = wp.zeros(n, dtype=float, device=dev)
        self.episode_length = wp.zeros(n, dtype=int, device=dev)
        self.step_counter = wp.zeros(1, dtype=int, device=dev)
        self.rate = wp.ones(n, dtype=float, device=dev)  # clip rate ρ per env (1 unless the timing is free)
        # Stride ratio s per env and progress P (clip seconds at full stride, dP/dt = ρ s): the stride pace.
        self.stride = wp.ones(n, dtype=float, device=dev)
        self.ref_progress = wp.zeros(n, dtype=float, device=dev)
        self._next_progress = wp.zeros(n, dtype=float, device=dev)
        self._future_progress = wp.zeros(n, dtype=float, device=dev)
        self.all_envs = wp.ones(n, dtype=int, device=dev)
        self.start_phase = wp.zeros(n, dtype=float, device=dev)
        self.env_clip = wp.zeros(n, dtype=int, device=dev)  # the clip each env tracks this episode
        self.env_duration = wp.zeros(n, dtype=float, device=dev)  # that clip's cycle [s]
        self.fixed_clip = wp.full(n, -1, dtype=int, device=dev)  # -1: drawn at reset by weight
        self._set_body_arrays(bodies)

        self.ref_now = ReferenceState.allocate(n, dev)
        self.ref_next = ReferenceState.allocate(n, dev)
        self._next_time = wp.zeros(n, dtype=float, device=dev)
        # Reference at clip time + k·dt for each k of ``future_frames`` (evaluated with ``ref_next``).
        self.ref_future = [ReferenceState.allocate(n, dev) for _ in self.future_frames]
        self._future_time = wp.zeros(n, dtype=float, device=dev)
        self._root_pos = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._root_vel = wp.zeros(n, dtype=wp.vec3, device=dev)
        # The state reached and its reference, kept before any reset (evaluation records them).
        self._final_copies = []
        for name, src in (("final_body_pos", self.character.body_pos), ("final_body_quat", self.character.body_quat),
                          ("final_local_q", self.character.local_q),
                          ("final_local_ang_vel", self.character.local_ang_vel),
                          ("final_ref_body_pos", self.ref_next.body_pos),
                          ("final_ref_body_quat", self.ref_next.body_quat)):
            dst = wp.zeros_like(src)
            setattr(self, name, dst)
            self._final_copies.append((dst, src))

        # Zero-copy torch views.
        self.obs_t = wp.to_torch(self.obs)
        self.final_obs_t = wp.to_torch(self.final_obs)
        self.actions_t = wp.to_torch(self.actions)
        self.rewards_t = wp.to_torch(self.rewards)
        self.terms_t = wp.to_torch(self.reward_terms)
        self.done_t = wp.to_torch(self.done)
        self.time_out_t = wp.to_torch(self.time_out)
        self.cause_t = wp.to_torch(self.cause)
        self.episode_length_t = wp.to_torch(self.episode_length)
        self._graph = FrameGraph(self.wp_device, enabled=self._graph_ok())

    # ------------------------------------------------------------------ setup

    def _setup_actions(self, types, control_cfg):
        action_body, action_component = [], []
        for b, jtype in enumerate(types):
            if jtype == skeleton.JOINT_SPHERICAL:
                action_body += [b, b, b]
                action_component += [0, 1, 2]
            elif jtype == skeleton.JOINT_REVOLUTE:
                action_body.append(b)
                action_component.append(0)
        # The free timing's clip rate is the last action (no body: scatter_action skips it).
        self.num_actions = len(action_body) + int(self.free_timing)
        self._action_body = wp.array(action_body, dtype=int, device=self.wp_device)
        self._action_component = wp.array(action_component, dtype=int, device=self.wp_device)
        self.action_scale = float(control_cfg.action_scale)
        self.action_clip = float(control_cfg.action_clip)

    def _set_body_arrays(self, bodies: BodyBatch):
        self.bodies = bodies
        self.library = MotionLibrary(self.clips, bodies, weights=self.clip_weights, device=self.wp_device,
                                     joint_types=self.sim.joint_types_np)
        if self.stride_pace:
            self.library.enable_stride_pace()
        theta = theta_of(bodies.betas, self.base_betas, self.reward_cfg, relative_strength(bodies, self.base_body))
        self.reward.set_bodies(bodies, theta, self.sim.body_mass, self.sim.body_com)
        self.observation.set_bodies(bodies, self.shape_mean, self.shape_std)
        self.termination.set_bodies(bodies)
        # One clip's cycle [s] (None for a library of several: each env has its own, ``env_duration``).
        self.clip_duration = float(self.library.durations[0]) if self.library.count == 1 else None

    @property
    def theta_np(self) -> np.ndarray:
        """Each body's θ (host copy; the value set by :meth:`set_theta`, if any)."""
        return self.reward.theta_np

    @property
    def _theta(self) -> wp.array:
        """This episode's θ per env (N,)."""
        return self.reward.theta

    @property
    def _shape_state(self) -> wp.array:
        """The bodies' normalized shape state (N, 2B)."""
        return self.observation.shape_state

    @property
    def _future_columns(self) -> tuple[int, ...]:
        """First observation column of each future frame's reference block."""
        return self.observation.future_columns

    @property
    def reference(self) -> ReferenceMotion:
        """The retargeted clip of a one-clip env (a library of several: ``library.references[c]``)."""
        if self.library.count != 1:
            raise AttributeError(f"this env tracks {self.library.count} clips ({', '.join(self.library.names)}): "
                                 "use env.library.references[c]")
        return self.library.references[0]

    def set_clips(self, clips) -> None:
        """Fixes the clip of each env (index or name of the library, one per env; -1 or None: drawn at every
        reset by weight), used from the next reset on (evaluation per clip). Host-side call, before ``reset``."""
        values = np.broadcast_to(np.asarray([-1] if clips is None else clips, dtype=object), (self.num_envs,))
        index = np.array([-1 if v is None else (self.library.index(v) if isinstance(v, str) else int(v))
                          for v in values], dtype=np.int32)
        if not np.all((index >= -1) & (index < self.library.count)):
            raise ValueError(f"set_clips: clip indices must lie in [-1, {self.library.count}), got {index}")
        self.fixed_clip.assign(index)

    def set_start_phases(self, phases) -> None:
        """Fixed start phase per env [fraction of the clip, in [0, 1)], used at every reset when
        ``random_start`` is off (evaluation from several phases). Host-side call, before ``reset``."""
        phases = np.asarray(phases, dtype=np.float32).reshape(-1)
        if phases.shape[0] != self.num_envs or not np.all((phases >= 0.0) & (phases < 1.0)):
            raise ValueError(f"set_start_phases: expected {self.num_envs} phases in [0, 1), got {phases}")
        self.start_phase.assign(phases)

    def set_theta(self, theta) -> None:
        """Fixes θ per env (a scalar or one value per env) in place of the shape mapping, with no sampling
        at resets (evaluation at a chosen θ). Host-side call, before ``reset``."""
        self.reward.set_theta(theta)
        self._graph.invalidate()

    def set_bodies(self, bodies: BodyBatch):
        """Replace every env's body in place (no world rebuild); episodes restart. Host-side call, made
        between rollouts (e.g. per-iteration body resampling)."""
        if bodies.count != self.num_envs:
            raise ValueError(f"set_bodies: {bodies.count} bodies for {self.num_envs} envs")
        self.sim.set_bodies(bodies, base_subtree_mass=self.base_subtree_mass, control=self.control)
        self._set_body_arrays(bodies)
        self._graph.invalidate()
        self.reset()

    # ------------------------------------------------------------------ launches

    def _launch_observation(self, out, mask=None):
        """The observation of every env (``mask`` None) or of the masked envs into ``out``."""
        self.observation.launch(out, self.all_envs if mask is None else mask, self.character, self.ref_next,
                                self.ref_future, self.reward.theta, self.env_duration, self.ref_time)

    def _evaluate_next(self, mask=None):
        """Reference at the next frame (clip time + dt) into ``ref_next`` and at each future frame (clip time
        + k·dt) into ``ref_future`` (only the envs of ``mask``). Looping clips wrap, others clamp, as
        ``MotionLibrary.evaluate`` does for any clip time."""
        wp.launch(ktiming.offset_time_kernel, dim=self.num_envs, inputs=[self.frame_dt, self.rate, self.ref_time],
                  outputs=[self._next_time], device=self.wp_device)
        self._evaluate_at(self._next_time, self._next_progress, self.frame_dt, self.ref_next, mask)
        for k, ref in zip(self.future_frames, self.ref_future, strict=True):
            wp.launch(ktiming.offset_time_kernel, dim=self.num_envs,
                      inputs=[k * self.frame_dt, self.rate, self.ref_time], outputs=[self._future_time],
                      device=self.wp_device)
            self._evaluate_at(self._future_time, self._future_progress, k * self.frame_dt, ref, mask)

    def _evaluate_at(self, times, progress, offset, ref, mask):
        """The reference at clip times ``times`` (``offset`` [s] of real time after now) into ``ref``; under
        the stride pace at the stride and progress reached then (``progress``: scratch)."""
        if self.stride_pace:
            wp.launch(ktiming.offset_progress_kernel, dim=self.num_envs,
                      inputs=[offset, self.rate, self.stride, self.ref_progress], outputs=[progress],
                      device=self.wp_device)
            self.library.evaluate(times, ref, mask, self.env_clip, self.stride, progress)
        else:
            self.library.evaluate(times, ref, mask, self.env_clip)
        self._scale_velocities(ref, mask)

    def _scale_velocities(self, ref, mask):
        """Reference velocities at the env's clip rate (free timing only; ρ = 1 otherwise)."""
        if not self.free_timing:
            return
        wp.launch(ktiming.scale_reference_velocity_kernel, dim=(self.num_envs, skeleton.BODY_COUNT),
                  inputs=[self.rate, self.all_envs if mask is None else mask],
                  outputs=[ref.body_lin_vel, ref.body_ang_vel, ref.joint_ang_vel], device=self.wp_device)

    def _launch_reset(self, mask):
        """Reset masked envs in a clip at a new phase: reference state initialization, masked, on device."""
        lib = self.library
        wp.launch(kreset.reset_phase_kernel, dim=self.num_envs,
                  inputs=[int(self.cfg.seed), lib.durations_wp, lib.cumulative_wp, int(self.cfg.random_start),
                          self.start_phase, self.fixed_clip, mask, self.step_counter],
                  outputs=[self.ref_time, self.episode_length, self.env_clip, self.env_duration],
                  device=self.wp_device)
        wp.launch(kreset.reset_rate_kernel, dim=self.num_envs, inputs=[mask], outputs=[self.rate],
                  device=self.wp_device)
        wp.launch(ktiming.reset_progress_kernel, dim=self.num_envs, inputs=[mask, self.ref_time],
                  outputs=[self.stride, self.ref_progress], device=self.wp_device)
        self.reward.reset(mask, self.cfg.seed, self.step_counter)
        if self.stride_pace:  # only the reset envs (s = 1 there)
            self.library.evaluate(self.ref_time, self.ref_now, mask, self.env_clip, self.stride, self.ref_progress)
        else:
            self.library.evaluate(self.ref_time, self.ref_now, mask, self.env_clip)
        wp.launch(kreset.root_from_reference_kernel, dim=self.num_envs,
                  inputs=[self.ref_now.body_pos, self.ref_now.body_lin_vel],
                  outputs=[self._root_pos, self._root_vel], device=self.wp_device)
        self.sim.set_state(self.state, self.control, mask, self._root_pos, self._root_vel, self.ref_now.joint_q,
                           self.ref_now.joint_ang_vel)

    def _step_launches(self):
        n = self.num_envs
        dev = self.wp_device
        wp.launch(kaction.scatter_action_kernel, dim=n,
                  inputs=[self._action_body, self._action_component, self.action_scale, self.action_clip,
                          self.actions],
                  outputs=[self.control.action], device=dev)
        if self.free_timing:
            # The policy's clip rate for this frame; the frame's reference follows it.
            wp.launch(ktiming.rate_from_action_kernel, dim=n,
                      inputs=[self.num_actions - 1, float(self.cfg.rate_scale), float(self.cfg.rate_range[0]),
                              float(self.cfg.rate_range[1]), self.action_clip, self.actions],
                      outputs=[self.rate], device=dev)
            if self.stride_pace:
                wp.launch(ktiming.stride_from_rate_kernel, dim=n, inputs=[self._stride_exponent, self.rate],
                          outputs=[self.stride], device=dev)
            self._evaluate_next()
        # PD targets: the reference at the frame being stepped to, ``ref_next`` (every reset, step and
        # state load ends with it evaluated at clip time + ρ·dt; with free timing it was just re-evaluated at
        # the rate this action chose).
        self.sim.set_reference(self.control, self.ref_next)
        self.sim.step(self.state, self.state_next, self.control)
        self.state.assign(self.state_next)
        if self.stride_pace:
            wp.launch(ktiming.offset_progress_kernel, dim=n,
                      inputs=[self.frame_dt, self.rate, self.stride, self.ref_progress], outputs=[self.ref_progress],
                      device=dev)
        wp.launch(ktiming.advance_time_kernel, dim=n, inputs=[self.frame_dt, self.rate, self.ref_time],
                  outputs=[self.ref_time, self.episode_length], device=dev)
        self.sim.read_state(self.state, self.character)
        ref = self.ref_next  # evaluated at the new time
        self.reward.launch(self.rate, self.stride, self.character, self.control.torque, ref, self.reward_terms,
                           self.rewards)
        self.termination.launch(self.character, ref, self.episode_length, self.done, self.time_out, self.cause)
        for dst, src in self._final_copies:
            wp.copy(dst, src)
        # The state reached, observed once (before any reset: the final observation, for time-out
        # bootstrapping); the envs that do not reset keep it as their observation.
        self._evaluate_next()
        self._launch_observation(self.obs)
        wp.copy(self.final_obs, self.obs)
        # Exploded worlds: keep their NaNs out of rewards, logged means and V(final_obs).
        self.termination.sanitize(self.cause, self.reward_terms, self.rewards, self.final_obs)
        wp.launch(kreset.count_step_kernel, dim=1, inputs=[self.step_counter], device=dev)
        self._launch_reset(self.done)
        # The reset envs only: their new state, reference and observation.
        self.sim.read_state(self.state, self.character, self.done)
        self._evaluate_next(self.done)
        self._launch_observation(self.obs, self.done)

    # ------------------------------------------------------------------ VecEnv

    def _reset_launches(self):
        wp.launch(kreset.count_step_kernel, dim=1, inputs=[self.step_counter], device=self.wp_device)
        self._launch_reset(self.all_envs)
        self.sim.read_state(self.state, self.character)
        self._evaluate_next()
        self._launch_observation(self.obs)

    def reset(self) -> torch.Tensor:
        """Reset every env in a clip at a random phase; returns the observations (a view)."""
        self._reset_launches()
        streams = self._streams()
        if streams is not None:
            streams[0].wait_stream(streams[1])
        return self.obs_t

    def warm_up(self, workers: int | None = None) -> dict:
        """Compile (or load from the kernel cache) every Warp module a reset and a step launch, ``workers``
        modules at a time (None: ``sim.compile_workers``, whose None is ``os.cpu_count()``), before the first
        reset; a no-op returning ``{"skipped": ...}`` for 0 or 1 worker. The reset and the step run dry
        (``sim.warmup``: no launch, no write to the env's memory, host state restored), so what follows is
        exactly what it would be without the warm-up. Returns the warm-up's counts and seconds."""
        from shapeverse_warp.sim.warmup import compile_workers, preload

        workers = compile_workers(self.sim.cfg.compile_workers if workers is None else workers)
        if workers <= 1:
            return {"skipped": "compile_workers <= 1"}
        keep = (self, self.sim, self.sim.solver, self.control, self.character, self.observation, self.reward,
                self.termination, self.library, self._graph)

        def frame():
            self._reset_launches()
            self._step_launches()

        return preload(frame, workers, keep=keep)

    def get_observations(self) -> torch.Tensor:
        return self.obs_t

    def _graph_ok(self) -> bool:
        return bool(self.cfg.use_graph and self.sim.cfg.use_graph and self.sim.graph_supported())

    def _streams(self):
        """(torch's current stream as a Warp stream, Warp's stream) on CUDA; None on the CPU. Wrapped once
        per torch stream (registering an external stream is not free)."""
        if not self.wp_device.is_cuda:
            return None
        torch_stream = torch.cuda.current_stream(self.device)
        if getattr(self, "_stream_pair_key", None) != torch_stream.cuda_stream:
            self._stream_pair = (wp.stream_from_torch(torch_stream), wp.get_stream(self.wp_device))
            self._stream_pair_key = torch_stream.cuda_stream
        return self._stream_pair

    def step(self, actions: torch.Tensor):
        """One policy frame for every env; returns (obs, rewards, dones, extras) as torch views."""
        self.actions_t.copy_(actions.reshape(self.num_envs, self.num_actions))
        streams = self._streams()
        if streams is not None:
            # Torch and Warp work on different CUDA streams: order them on the device, without a host sync.
            streams[1].wait_stream(streams[0])
        self._graph.launch(self._step_launches)
        if streams is not None:
            streams[0].wait_stream(streams[1])
        dones = self.done_t.bool()
        log = {f"reward/{name}": self.terms_t[:, i].mean() for i, name in enumerate(REWARD_TERMS)}
        for code, name in enumerate(TERMINATION_CAUSES, start=1):
            log[f"termination/{name}"] = (self.cause_t == code).float().mean()
        extras = {"time_outs": self.time_out_t.bool(), "final_obs": self.final_obs_t, "log": log,
                  "episode_terms": {name: self.terms_t[:, REWARD_COLUMN[name]] for name in ("imitation", "energy")}}
        return self.obs_t, self.rewards_t, dones, extras

    # ------------------------------------------------------------------ checkpoint state

    def state_dict(self) -> dict:
        """Everything needed to continue exactly: engine coordinates, clip times, episode lengths."""
        return {
            "joint_q": self.state.joint_q.numpy().copy(),
            "joint_qd": self.state.joint_qd.numpy().copy(),
            "ref_time": self.ref_time.numpy().copy(),
            "episode_length": self.episode_length.numpy().copy(),
            "step_counter": self.step_counter.numpy().copy(),
            "theta": self.reward.theta.numpy().copy(),
            "rate": self.rate.numpy().copy(),
            "stride": self.stride.numpy().copy(),
            "ref_progress": self.ref_progress.numpy().copy(),
            "env_clip": self.env_clip.numpy().copy(),
        }

    def load_state_dict(self, state: dict):
        if state["ref_time"].shape[0] != self.num_envs:
            raise ValueError(f"env state for {state['ref_time'].shape[0]} envs, this env has {self.num_envs}")
        self.state.joint_q.assign(state["joint_q"])
        self.state.joint_qd.assign(state["joint_qd"])
        self.ref_time.assign(state["ref_time"])
        self.episode_length.assign(state["episode_length"])
        self.step_counter.assign(state["step_counter"])
        if "theta" in state:
            self.reward.theta.assign(state["theta"])
        if "rate" in state:
            self.rate.assign(state["rate"])
        # An older state has no stride pace: full stride, progress = clip time.
        self.stride.assign(state.get("stride", np.ones(self.num_envs, dtype=np.float32)))
        self.ref_progress.assign(state.get("ref_progress", state["ref_time"]))
        clip = np.asarray(state.get("env_clip", np.zeros(self.num_envs)), dtype=np.int32)
        if clip.shape != (self.num_envs,) or clip.min() < 0 or clip.max() >= self.library.count:
            raise ValueError(f"env state: clip indices {np.unique(clip)} do not fit this env's "
                             f"{self.library.count} clip(s)")
        self.env_clip.assign(clip)
        self.env_duration.assign(self.library.durations[clip].astype(np.float32))
        self.sim.refresh_kinematics(self.state)
        self.sim.read_state(self.state, self.character)
        self._evaluate_next()
        self._launch_observation(self.obs)

