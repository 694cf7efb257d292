"""Runtime settings: one dataclass per configuration group, with every default, and :class:`RunSettings`, the
tree of all of them that the entry builds once from the composed hydra config and passes down.

The one home of the settings' schemas and defaults (every group's: body, motion, sim, control, reward, env,
ppo, train, export). The implementations (``sim.world``, ``env``, ``rl``)
import their settings from here, and the hydra schemas (:mod:`shapeverse_warp.config`) are generated from
these classes, so a default lives in one place. Nothing here imports an implementation. The range rules of
every field live in :mod:`shapeverse_warp.validation` (which names the config key in its errors); the
``validate`` methods and the table methods apply them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from shapeverse_warp.joint_tables import (  # noqa: F401 (the tables' defaults, under the names callers use)
    DEFAULT_EFFORT_WEIGHTS,
    DEFAULT_GAINS,
    DEFAULT_STRENGTH_BMI_LOSS,
    DEFAULT_STRENGTH_PER_FFM,
    JOINT_GROUP,
    STRENGTH_MODELS,
)
from shapeverse_warp.validation import check_field, check_settings


class _Group:
    """Read like the DictConfig group it is built from: ``group.get(key, default)`` as well as attributes."""

    def get(self, key: str, default=None):
        return getattr(self, key, default)



@dataclass
class SimConfig(_Group):
    """Physics settings (hydra group ``sim``).

    Attributes:
        fps: policy / control rate [Hz].
        substeps: physics substeps per policy frame.
        solver: "mujoco_warp" (MuJoCo-Warp on the array device) or "mujoco_c" (MuJoCo C; one world).
        iterations: constraint solver iterations.
        constraint_solver: MuJoCo's constraint solver, "newton" (exact Newton steps on the dense Hessian) or
            "cg" (conjugate gradient, no factorization).
        tolerance: solver tolerance (None: Newton's default); iterations stop below it.
        jacobian: constraint Jacobian layout, "auto" (dense below 60 DOF), "dense" or "sparse".
        ls_iterations: line-search iterations.
        integrator: MuJoCo integrator ("implicitfast" treats joint damping implicitly).
        cone: friction cone ("pyramidal" or "elliptic").
        friction: ground and body sliding friction coefficient.
        armature: joint armature [kg m^2] added to every actuated DOF.
        self_collision: collide non-adjacent bodies of one character.
        self_collision_pairs: which of them: "all" (every pair not parent and child) or "limbs" (arms against
            trunk and thighs, leg against leg: the pairs that touch in human motion); rest overlaps are
            filtered either way.
        revolute_as_spherical: make knees, elbows and toes ball joints.
        nconmax: contacts per world (None: sized from the self-collision pairs, ``sim.world.CAPACITY``).
        njmax: constraint rows per world (None: sized from the self-collision pairs, in proportion to nconmax).
        use_graph: let callers capture a frame (physics, or the env's whole step) in one Warp graph (CUDA; CPU too
            where Warp supports it).
        compile_workers: threads that compile the Warp modules of the env's build, reset and step in parallel
            when the env is built (``sim.warmup``: the named modules before the build, the rest after a dry reset
            and step, ``ImitationEnv.warm_up``; None: ``os.cpu_count()`` shared among the ranks of the host,
            ``LOCAL_WORLD_SIZE``; 0 or 1: off, each module compiled when first launched). The results are the same
            either way.
    """

    fps: float = 60.0
    substeps: int = 4
    solver: str = "mujoco_warp"
    iterations: int = 20
    constraint_solver: str = "newton"
    tolerance: float | None = None
    jacobian: str = "auto"
    ls_iterations: int = 10
    integrator: str = "implicitfast"
    cone: str = "pyramidal"
    friction: float = 1.0
    armature: float = 0.02
    self_collision: bool = True
    self_collision_pairs: str = "limbs"
    revolute_as_spherical: bool = False
    nconmax: int | None = None
    njmax: int | None = None
    use_graph: bool = True
    compile_workers: int | None = None


@dataclass
class ControlConfig(_Group):
    """PD control settings (hydra group ``control``).

    Attributes:
        gains: group -> [kp, kd, torque_limit] for the base body; groups in ``JOINT_GROUP`` (the limit is used by
            the ``similar`` strength model only); default ``DEFAULT_GAINS`` (a group left out, or None, keeps
            its default).
        scale_with_subtree_mass: scale kp, kd (and, with ``similar`` strength, the limits) per joint by
            m_J / m_J(base body).
        strength: the torque limits. ``muscle``: τ_max = s_J · FFM (fat-free mass from height, mass and gender;
            ``body.strength``), the limit applied to the whole PD torque, damping included: a heavy body is
            stronger in absolute terms and weaker for its weight. ``similar``: the limits scale with m_J like
            the gains (every body equally strong for its weight) and clamp only the spring part.
        strength_per_ffm: s_J [N m per kg of FFM] by strength joint (hip, knee, ankle, toe, spine, neck, collar,
            shoulder, elbow, wrist); default ``DEFAULT_STRENGTH_PER_FFM`` (a joint left out keeps its default).
        strength_bmi_loss: muscle quality (``muscle`` strength): strength joint -> fraction of s_J lost per BMI
            unit above ``strength_bmi_reference`` (``body.strength.muscle_quality``; floor 0.5), the torque per kg
            of fat-free mass that obese adults lack beyond what FFM carries. Empty: none.
        strength_bmi_reference: BMI [kg/m²] below which no muscle quality is lost.
        damping_in_solver: apply the kd term as implicit joint damping in the solver (stable for any kd)
            instead of explicitly in joint_f; the reported torque includes it either way.
        action_scale: policy action (in [-1, 1] after clipping) -> PD target offset [rad].
        action_clip: clip raw actions to [-action_clip, action_clip].
        gravity_compensation: add to every joint the torque that holds its subtree against gravity in the
            current pose (exact with the root held; off by default: the paper's policy learns to carry its
            weight).
        clamp_targets_to_limits: clamp every PD target (reference plus action) into the skeleton's joint
            limits (rotation-vector components for ball joints, which get no limits in the solver).
        interpolate_reference: move the PD reference through the frame, from the previous frame's to this
            frame's (slerp; reached at the last substep), instead of holding the frame's end target for
            every substep, which leaves moving joints about half a frame behind at any gains.
    """

    gains: dict | None = field(default_factory=lambda: {name: list(value) for name, value in DEFAULT_GAINS.items()})
    scale_with_subtree_mass: bool = True
    strength: str = "muscle"
    strength_per_ffm: dict = field(default_factory=lambda: dict(DEFAULT_STRENGTH_PER_FFM))
    strength_bmi_loss: dict = field(default_factory=lambda: dict(DEFAULT_STRENGTH_BMI_LOSS))
    strength_bmi_reference: float = 25.0
    damping_in_solver: bool = True
    action_scale: float = 0.5
    action_clip: float = 1.0
    gravity_compensation: bool = False
    clamp_targets_to_limits: bool = True
    interpolate_reference: bool = True

    def group_gains(self) -> dict:
        """(kp, kd, torque_limit) by joint group, the defaults with ``gains`` applied (ConfigError, naming the
        group, for an unknown group or a bad entry)."""
        check_field("control", "gains", self.gains)
        gains = dict(DEFAULT_GAINS)
        for name, value in (self.gains or {}).items():
            gains[name] = tuple(float(v) for v in value)
        return gains

    def strength_table(self) -> dict:
        """s_J [N m per kg of FFM] by strength joint, the defaults with ``strength_per_ffm`` applied (ConfigError,
        naming the field, for an unknown strength model or joint, or a value <= 0)."""
        check_field("control", "strength", self.strength)
        check_field("control", "strength_per_ffm", self.strength_per_ffm)
        table = dict(DEFAULT_STRENGTH_PER_FFM)
        table.update({name: float(value) for name, value in (self.strength_per_ffm or {}).items()})
        return table


@dataclass
class RewardConfig(_Group):
    """Reward settings (hydra group ``reward``).

    Attributes:
        weights: w_p, w_v, w_e, w_c of the imitation reward R_i.
        scales: exponent scales of r_p, r_v, r_e, r_c (DeepMimic: 2, 0.1, 40, 10).
        energy_k: k in R_e = exp(-k Σ_J ‖m_J τ_J‖²) [1/(kg N m)²]; calibrated so that PD tracking of the
            walk by the base body gives R_e ≈ 0.5 (scripts/calibrate_energy_k.py, docs/REWARD.md).
        theta_scale: θ = min(theta_max, theta_scale · ‖β − β_base‖) (β in population standard
            deviations; with 0.25 and theta_max 1, θ reaches 1 at ‖Δβ‖ = 4, the corners of |β| ≤ 3).
        theta_max: upper bound of θ.
        theta_sample_probability: the θ-conditioned mode's distribution: at every reset an env's θ is,
            with this probability, a uniform draw in [0, 1), else its body's shape θ (0: always the shape
            θ). Use with ``env.observe_theta`` so the policy knows the trade-off it is rewarded for.
        theta_mode: how a body's θ follows from its shape. ``need``: from what the body lacks, girth above the
            base body and strength below it, θ = min(theta_max, theta_scale · (max(0, β1 − β1_base)
            + theta_strength_scale · max(0, 1 − s))), s = FFM/(M·L) relative to the base body
            (``body.strength.relative_strength``); a thin or strong body keeps θ ≈ 0. ``similar``: the paper's
            distance θ = min(theta_max, theta_scale · ‖β − β_base‖), the same for thin and heavy bodies.
        theta_strength_scale: weight of the strength deficit in the ``need`` θ (in units of β1).
        energy: the form of R_e. ``effort``: R_e = exp(−effort_k Σ_J w_J ‖τ_J / τ_max,J‖² / Σ_J w_J), the torque
            as a fraction of what the joint can exert (every body feels it, whatever its mass), per-joint
            weights ``effort_weights``. ``similar``: the paper's R_e = exp(−energy_k Σ_J ‖m_J τ_J‖²) with one k.
        effort_k: k of the ``effort`` form (dimensionless); calibrated so that the presets' mean R_e at θ = 0
            lies in 0.3–0.7 (scripts/calibrate_physiology.py, docs/REWARD.md).
        effort_weights: w_J by strength joint (``body.strength.STRENGTH_JOINT``); default
            ``DEFAULT_EFFORT_WEIGHTS`` (a joint left out keeps its default).
        feet: how the end-effector term judges hands and feet. ``heading``: their positions relative to the root
            in the character's heading frame, the lateral error free up to θ·``lateral_freedom`` (a body may
            choose its step width). ``similar``: world positions, no freedom.
        lateral_freedom: lateral end-effector error [m] without cost at θ = 1 (``heading`` feet).
        timing_scale: the imitation reward's cost of playing the clip at another rate ρ, a factor
            exp(−timing_scale (ρ − 1)²) on R_i (with ``env.timing: free``; 4.7: ρ = 0.85 costs 10 %).
        timing_theta: scale the timing cost by (1 − θ): a body paid for its effort (θ > 0) may choose its pace
            in proportion.
        effort_per: ``second``: the effort term judges each frame's effort; ``metre``: the effort per metre
            travelled (the frame's effort divided by the clip rate ρ), so walking slower saves effort only where
            it lowers the effort per step more than it lengthens the time per metre (the cost of transport).
    """

    weights: tuple = (0.65, 0.1, 0.15, 0.1)
    scales: tuple = (2.0, 0.1, 40.0, 10.0)
    # Measured by scripts/calibrate_energy_k.py (base body, walk, root held on the reference, zero actions,
    # one cycle, 4 substeps, CPU): mean Σ_J ‖m_J τ_J‖² = 6.59e6 (kg N m)², k = ln 2 / mean = 1.05e-7; docs/REWARD.md.
    energy_k: float = 1.05e-7
    theta_scale: float = 0.15
    theta_max: float = 0.7
    theta_sample_probability: float = 0.0
    theta_mode: str = "need"
    theta_strength_scale: float = 4.0
    energy: str = "effort"
    # Measured by scripts/calibrate_physiology.py control.strength=muscle reward.energy=effort (shipped population
    # policy, the five presets, 5 s, CPU): mean E = 0.0903, k = ln 2 / mean = 7.68; mean R_e 0.42-0.65 per preset,
    # legs 96-97 % of Σ w_J ‖τ_J/τ_max‖² (docs/REWARD.md).
    effort_k: float = 7.7
    effort_weights: dict = field(default_factory=lambda: dict(DEFAULT_EFFORT_WEIGHTS))
    feet: str = "heading"
    lateral_freedom: float = 0.1
    timing_scale: float = 4.7
    timing_theta: bool = True
    effort_per: str = "metre"

    def joint_weights(self) -> dict:
        """w_J by strength joint, the defaults with ``effort_weights`` applied (ConfigError naming the joint)."""
        check_field("reward", "effort_weights", self.effort_weights)
        weights = dict(DEFAULT_EFFORT_WEIGHTS)
        weights.update({name: float(value) for name, value in (self.effort_weights or {}).items()})
        return weights

    def validate(self) -> RewardConfig:
        """Raises ConfigError naming the first field out of range (:data:`shapeverse_warp.validation.RULES`);
        returns self."""
        return check_settings("reward", self)


@dataclass
class EnvConfig(_Group):
    """Environment settings (hydra group ``env``).

    Attributes:
        num_envs: number of environments (one character each).
        max_episode_length: frames before a time-out.
        early_termination: end episodes on fall, non-foot contact and tracking failure.
        pelvis_fraction: fall when the pelvis is below this fraction of standing height.
        head_fraction: fall when the head is below this fraction of standing height.
        contact_height: a non-foot capsule whose lowest point is below this height [m] touches the ground.
        tracking_threshold: mean body-position error [m] that ends an episode (PHC: 0.25).
        velocity_bound: linear speed [m/s] beyond which a world counts as exploded (angular: 4×).
        random_start: reset at a random clip phase (else at t = 0).
        seed: seed of the reset phases.
        use_graph: capture the whole step in one graph.
        observe_theta: append the env's θ to the observation (the θ-conditioned mode).
        future_frames: policy frames k ≥ 2 after the current one whose reference (clip time t + k·dt) is
            appended to the observation, one reference block each, after θ (DeepMimic/PHC-style future
            frames; the next frame, k = 1, is always observed). Empty: off.
        timing: ``free``: the policy chooses the rate ρ at which it plays the clip, one more action (the last):
            ρ = clamp(1 + rate_scale · a, rate_range); the clip time advances by ρ·dt, reference velocities
            scale by ρ, and R_i pays exp(−reward.timing_scale (ρ − 1)²), so a body may walk at its own cadence.
            ``similar``: every body plays the clip at its own rate (ρ = 1).
        rate_range: [ρ_min, ρ_max] of the ``free`` timing.
        rate_scale: ρ per unit action.
        pace: how the reference follows ρ (``free`` timing). ``time_warp``: the clip is played at rate ρ, its
            joint angles and step length unchanged (speed ρ times the clip's). ``stride``: ρ is the cadence
            ratio and the stride shortens with it, s = ρ^(e/(1−e)): each joint's excursion and the root's sway
            scale by s (knees toward straight), speed ρ·s times the clip's (:mod:`shapeverse_warp.motion.stride`;
            straight looping clips only).
        step_length_exponent: e of step length ∝ speed^e under the ``stride`` pace (0.42: Kuo 2001, from
            Grieve's preferred speed–step length data).
    """

    num_envs: int = 8
    max_episode_length: int = 300
    early_termination: bool = True
    pelvis_fraction: float = 0.3
    head_fraction: float = 0.5
    contact_height: float = 0.005
    tracking_threshold: float = 0.25
    velocity_bound: float = 50.0
    random_start: bool = True
    seed: int = 0
    use_graph: bool = True
    observe_theta: bool = False
    future_frames: list[int] = field(default_factory=list)
    timing: str = "free"
    rate_range: tuple = (0.7, 1.15)
    rate_scale: float = 0.3
    pace: str = "time_warp"
    step_length_exponent: float = 0.42


@dataclass
class PPOConfig(_Group):
    """Every PPO hyperparameter (the schema of the hydra ``ppo`` group).

    Attributes:
        num_steps_per_env: rollout length per env per iteration (batch = num_steps_per_env · num_envs).
        num_learning_epochs: passes over the rollout per iteration.
        num_mini_batches: minibatches per pass.
        learning_rate: Adam learning rate at the start (and always, with the "fixed" schedule).
        schedule: "adaptive" (lr from KL) or "fixed".
        desired_kl: target KL(π_old‖π_new) per minibatch of the adaptive schedule.
        min_learning_rate: lower bound of the adaptive lr.
        max_learning_rate: upper bound of the adaptive lr.
        gamma: discount factor.
        lam: GAE λ.
        clip_param: ε of the clipped surrogate and of the value clipping.
        use_clipped_value_loss: clip the value update around the rollout's value estimates.
        value_loss_coef: weight of the value loss.
        entropy_coef: weight of the entropy bonus.
        max_grad_norm: global gradient-norm clip.
        advantage_normalization: "batch" (zero mean, unit std over the whole rollout of this rank),
            "minibatch" (per minibatch) or "none".
        bootstrap_time_outs: add γ·V(s_reached) to the reward of steps cut by the time limit.
        init_noise_std: initial σ of the Gaussian policy (action units).
        actor_hidden_dims: hidden widths of the policy mean MLP.
        critic_hidden_dims: hidden widths of the value MLP.
        activation: hidden activation ("elu", "relu", "tanh", "silu").
        normalize_observations: use the running observation normalizer.
        obs_clip: normalized observations are clipped to [−obs_clip, obs_clip].
        max_kl: KL early stop per iteration (None: off); see the module docstring.
        fused_optimizer: Adam with ``fused=True`` (one kernel for the whole step) when the parameters are on
            CUDA; on the CPU, Adam with ``foreach=True`` instead. Off: torch's default Adam (``foreach`` on
            CUDA, a per-parameter loop on the CPU). The optimizer state saved in checkpoints loads into
            either kind.
        tf32: TF32 float32 matmuls on CUDA (``torch.backends.cuda.matmul.allow_tf32``, set when the runner
            is built on a CUDA device; process-wide, so every float32 CUDA matmul after that, the env's
            torch code included). No effect on the CPU: the flag is not touched there.
        graph_rollout: on CUDA, capture the rollout's per-step policy work (normalization, sampling, value,
            normalizer accumulation) in one CUDA graph replayed every step (the env step stays outside).
            Same values as the eager rollout for the same inputs and generator state. On the CPU, or when
            capture fails, the same step function runs eagerly (warned once).
    """

    num_steps_per_env: int = 24
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    # Humanoid imitation: a fixed, small learning rate and small exploration, as imitation controllers such as
    # PHC use (σ = 0.1 on actions in [-1, 1] is 0.05 rad of PD-target noise at control.action_scale 0.5). The
    # adaptive-KL schedule drove the rate to its floor within one iteration here: 51 action dimensions make
    # even small Adam steps exceed a KL of 0.01.
    learning_rate: float = 5e-5
    schedule: str = "fixed"
    desired_kl: float = 0.01
    min_learning_rate: float = 1e-5
    max_learning_rate: float = 1e-2
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    use_clipped_value_loss: bool = True
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.0
    max_grad_norm: float = 1.0
    advantage_normalization: str = "batch"
    bootstrap_time_outs: bool = True
    init_noise_std: float = 0.1
    actor_hidden_dims: list[int] = field(default_factory=lambda: [512, 256, 128])
    critic_hidden_dims: list[int] = field(default_factory=lambda: [512, 256, 128])
    activation: str = "elu"
    normalize_observations: bool = True
    obs_clip: float = 5.0
    max_kl: float | None = None
    fused_optimizer: bool = False
    tf32: bool = False
    graph_rollout: bool = False

    def validate(self) -> PPOConfig:
        """Raises ConfigError naming the first field out of range (:data:`shapeverse_warp.validation.RULES`,
        and ``min_learning_rate <= max_learning_rate``); returns self."""
        return check_settings("ppo", self)


@dataclass
class BodyConfig(_Group):
    """Which bodies the envs get (hydra group ``body``). ``bodies``: preset names or dicts with keys among
    preset, betas, height, mass, bmi, gender, name; env i gets ``bodies[i % len(bodies)]``. ``base``: the base
    body B (θ = 0).
    ``random_count``: that many bodies drawn uniformly from the shape space (β0, β1 in ±``random_beta_max``,
    male and female alternating, seeded by ``random_seed``) join ``bodies``; the listed bodies are repeated
    so they keep ``preset_fraction`` of the envs (see :func:`shapeverse_warp.body.select.population_specs`).

    Geometry of the simulated capsules (:func:`shapeverse_warp.body.tissue.adjust_geometry`): ``thigh_tissue``
    [m per BMI unit above ``bmi_threshold``] of soft tissue on the thighs, so heavy thighs meet in the walk;
    ``straighten_legs``: remove the fitted mesh's frontal leg splay (the clip's rest pose has the legs
    straight down; the splay widened every reference step); ``rest_overlap``: ``per_body`` shrinks, in each
    body alone, the capsules of a colliding pair that overlap at rest (the pair stays on everywhere), ``batch``
    switches such a pair off in every world (the earlier behaviour); ``hip_abduction`` [degrees per BMI unit above
    ``bmi_threshold``]: each leg turned outward at rest, the soft tissue between heavy thighs holding the knees
    apart, so the reference a heavy body plays steps wider too (0: none).

    ``random_space``: where the random bodies come from: ``betas`` (uniform in the β box above) or ``height_bmi``
    (standing height uniform in ``random_height`` [m], BMI uniform in ``random_bmi`` [kg/m²], male and female
    alternating: the supported adult range, corners included)."""

    bodies: list[Any] = field(default_factory=lambda: ["base"])
    base: Any = "base"
    random_count: int = 0
    random_beta_max: float = 3.0
    random_seed: int = 0
    random_space: str = "betas"
    random_height: list[float] = field(default_factory=lambda: [1.55, 1.90])
    random_bmi: list[float] = field(default_factory=lambda: [16.0, 45.0])
    preset_fraction: float = 0.25
    thigh_tissue: float = 0.003
    bmi_threshold: float = 22.0
    straighten_legs: bool = True
    rest_overlap: str = "per_body"
    hip_abduction: float = 0.1


@dataclass
class MotionConfig(_Group):
    """Reference clip (hydra group ``motion``): an embedded name (walk, run) or a file path (AMASS .npz, .bvh,
    DeepMimic .txt/.json).

    For files (null: detected; see docs/MOTION.md): ``unit`` (m, cm, mm, inch, cmu or metres per unit),
    ``up`` / ``forward`` (the file's axes: x, y, z, -x, -y, -z), ``joint_map`` (a JSON/YAML file, or a
    mapping, of {file joint: canonical body}). ``shapeverse_warp.motion.load_motion(cfg.motion)`` reads
    them all. ``ground_contact``: auto | on | off, the per-body ground-contact cleanup of the reference
    (auto: on for files and the run, off for the embedded walk the shipped policy tracks). ``clips``: a
    motion library (a list of clip names or files, each loaded with these options) in place of ``clip``;
    each env tracks one of them per episode, drawn at reset with ``weights`` (null: equal)."""

    clip: str = "walk"
    clips: list | None = None
    weights: list | None = None
    unit: str | None = None
    up: str | None = None
    forward: str | None = None
    joint_map: Any = None
    ground_contact: str = "auto"


BY_DEVICE = {"num_envs": (4096, 16), "max_iterations": (1500, 150), "save_interval": (50, 10)}
"""``train`` fields whose value follows the device: (CUDA value, CPU value); a few envs and a short run on a
2-core CPU. :class:`TrainConfig`'s defaults are the CPU values."""


@dataclass
class TrainConfig(_Group):
    """Run settings (hydra group ``train``). ``device``: auto (CUDA when Warp sees one, else CPU), cpu, cuda:0.
    ``num_envs``: envs (per rank). ``resume``: false, true (latest checkpoint in the run directory) or a
    checkpoint path.
    ``init``: where a fresh run's policy starts: ``auto`` (the shipped policy on the CPU, which cannot
    learn a walk from scratch in minutes; from scratch on CUDA), ``scratch``, ``pretrained``,
    ``pretrained:<name>`` or a checkpoint path. ``finetune``: ``ppo`` settings applied on top of the
    group when the run starts from a trained policy (a KL-bounded update, so a small batch cannot undo
    the walk). ``kl_bounded``: false takes the ``ppo`` group as it is for such a run too (the full PPO step;
    ``train.finetune={}`` cannot say this: hydra merges a mapping into the defaults). ``keep_checkpoints``:
    the newest checkpoints kept (plus the final one and the one ``latest`` names); 0 keeps all.
    ``overwrite``: a run directory that already holds a run is refused
    unless ``resume`` continues it or ``overwrite`` replaces it (its checkpoints, metrics, events and
    evaluation are removed first). ``keep_best`` (with ``keep_best_start_phases``, ``keep_best_seconds``):
    a run from a trained policy ends with ``checkpoints/best.pt``, the best of the start policy and its
    checkpoints by a validation rollout, no worse than the start on any body (:mod:`shapeverse_warp.keep_best`).

    ``num_envs``, ``max_iterations`` and ``save_interval`` follow the device (:data:`BY_DEVICE`: CUDA value,
    CPU value); the defaults here are the CPU values, which the hydra schema turns into
    ``${sv.by_device:${train.device},CUDA,CPU}``."""

    max_iterations: int = 150
    seed: int = 0
    device: str = "auto"
    num_envs: int = 16
    resume: Any = False
    save_interval: int = 10
    distributed: bool = False
    progress_bar: bool = True
    evaluate_at_end: bool = True
    init: str = "auto"
    # A fine-tune's lr adapts to a small KL per minibatch and the update stops once KL(π_old‖π) exceeds
    # max_kl (measured: with 16 envs and the fixed lr the shipped policy moves by KL 0.3-1.1 per iteration
    # and stops walking within 60 iterations; docs/TRAINING.md).
    finetune: dict[str, Any] = field(default_factory=lambda: {
        "schedule": "adaptive", "desired_kl": 0.001, "min_learning_rate": 1.0e-7, "max_learning_rate": 5.0e-5,
        "max_kl": 0.002})
    kl_bounded: bool = True
    keep_checkpoints: int = 5
    overwrite: bool = False
    # A run that starts from a trained policy ends with the best of it and its checkpoints, never worse than
    # it on any listed body (shapeverse_warp/keep_best.py): each checkpoint is screened when saved on
    # body.bodies from clip time 0 and keep_best_start_phases seeded phases for keep_best_seconds; the best
    # is confirmed over the evaluation's start phases. false: the last checkpoint is the result.
    keep_best: bool = True
    keep_best_start_phases: int = 2
    keep_best_seconds: float = 2.0


@dataclass
class ExportConfig(_Group):
    """Outputs of evaluation (hydra group ``export``): USD stage, preview PNG (and ``preview_gif``: the animated
    side view, preview.gif, next to the filmstrip), biomechanics report. ``start_phases``: besides clip
    time 0, each body is also rolled out from this many seeded random phases of the clip
    (``phase_seed``); success is the fraction of all those rollouts that never terminate (the USD stage,
    preview and report show the rollout from clip time 0). ``theta``: null (each body's shape θ) or
    one value in [0, 1] for every body. ``theta_sweep``: θ values (e.g. [0, 0.25, 0.5, 0.75, 1]; [] none) at
    which every body is also rolled out
    (the θ study: ``theta_sweep.json``, ``theta_sweep.png`` and a report section). ``random_bodies``:
    that many random bodies of the shape space (``random_seed``; a seed other than training's
    ``body.random_seed`` gives bodies the policy never saw) are evaluated besides ``body.bodies``
    (``body.random_count`` is for training only). ``body_set``: null, or a named evaluation set of bodies
    (:data:`shapeverse_warp.body.sets.BODY_SETS`: ``bmi_sweep``, BMI 19–45 within each sex at one stature)
    rolled out instead of ``body.bodies`` and the random bodies; the report then adds the set's section.
    ``shown_bodies``: the most bodies a picture shows (preview.png, preview.gif, Figure 2 of the report): a larger
    set is shown by that many bodies chosen to span it (:func:`shapeverse_warp.body.sets.spanning_subset`: lowest
    and highest BMI of each sex, shortest, tallest); the stage, the tables and metrics.json keep every body;
    0: every body."""

    usd: bool = True
    usd_path: str = "rollout.usdc"
    preview: bool = True
    preview_gif: bool = True
    report: bool = True
    seconds: float = 6.0
    settle_seconds: float = 1.0
    character_spacing_m: float = 1.5
    ghost: bool = True
    # Five bodies x 9 starts x 6 s: 24 s of rollout, 42 s for the whole demo on a 2-core CPU (measured); the
    # report pools the gait cycles of every start phase (≈ 26 per body at 6 s).
    start_phases: int = 8
    phase_seed: int = 0
    theta: float | None = None
    theta_sweep: list[float] = field(default_factory=list)
    random_bodies: int = 0
    random_seed: int = 1
    body_set: str | None = None
    shown_bodies: int = 6


@dataclass
class RunSettings(_Group):
    """Every settings group of a run, typed: built once at the entry from the composed hydra config
    (:func:`shapeverse_warp.config.run_settings`) and passed down to the env factory, training and evaluation.

    ``ppo_finetune``: the ``train.finetune`` overrides applied to ``ppo`` (empty unless :meth:`finetuned`)."""

    body: BodyConfig = field(default_factory=BodyConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    export: ExportConfig = field(default_factory=ExportConfig)
    checkpoint: str | None = None
    ppo_finetune: dict = field(default_factory=dict)

    def finetuned(self) -> RunSettings:
        """A copy whose ``ppo`` has ``train.finetune`` applied on top (a run from a trained policy), unless
        ``train.kl_bounded`` is false (the ``ppo`` group as it is, no overrides).

        Raises:
            ConfigError: a ``train.finetune`` key that is not a ppo setting, or a value out of its range
                (the ``train.finetune`` rule of :data:`shapeverse_warp.validation.RULES`).
        """
        import copy
        import dataclasses

        overrides = dict(self.train.finetune or {})
        check_field("train", "finetune", overrides)
        if not self.train.kl_bounded:
            overrides = {}
        known = [f.name for f in dataclasses.fields(PPOConfig)]
        ppo = PPOConfig(**{**{name: copy.deepcopy(getattr(self.ppo, name)) for name in known}, **overrides})
        return dataclasses.replace(self, ppo=ppo, ppo_finetune=overrides)
