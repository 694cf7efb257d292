"""The physiology switches in a built env and in the composed config (docs/PHYSIOLOGY.md): muscle torque limits
s_J · FFM with FFM from the Janmahasatian equations computed here by hand, the earlier gain-table limits with
``strength=similar``, heavy bodies weaker per kg and stronger in absolute terms, the free timing's clip rate
(clock, reference velocities, action size, the timing reward factor), and the config group's defaults, its
``similar`` file and refusals of bad values.

CPU, 2-3 envs, a few frames. Oracles: the published FFM equations and the old gain table written out here,
the clip time summed in float32 here, the reference evaluated on its own at the env's clip time.
"""

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from shapeverse_warp.body import skeleton
from shapeverse_warp.config import register, run_settings
from shapeverse_warp.env.factory import make_env
from shapeverse_warp.env.imitation_env import REWARD_TERMS, EnvConfig
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.settings import DEFAULT_STRENGTH_PER_FFM, ControlConfig
from shapeverse_warp.validation import RULES, validate_config

CONF = Path(__file__).resolve().parents[1] / "conf"
BODIES = ["base", "large_1", "large_2"]
f32 = np.float32

# Strength joint of each body's parent-end joint, written out here (None: the root, no limit).
STRENGTH = {
    "pelvis": None, "left_hip": "hip", "right_hip": "hip", "left_knee": "knee", "right_knee": "knee",
    "left_ankle": "ankle", "right_ankle": "ankle", "left_toe": "toe", "right_toe": "toe", "spine1": "spine",
    "spine2": "spine", "spine3": "spine", "neck": "neck", "head": "neck", "left_collar": "collar",
    "right_collar": "collar", "left_shoulder": "shoulder", "right_shoulder": "shoulder", "left_elbow": "elbow",
    "right_elbow": "elbow", "left_wrist": "wrist", "right_wrist": "wrist",
}
# The earlier pipeline's torque limits of the base body [N m] (conf/control/default.yaml's third gain column).
OLD_LIMIT = {"hip": 400.0, "knee": 400.0, "ankle": 400.0, "toe": 80.0, "spine": 500.0, "neck": 150.0,
             "collar": 200.0, "shoulder": 200.0, "elbow": 200.0, "wrist": 60.0}


def _ffm(mass, height, gender):
    """Janmahasatian et al. (2005): FFM [kg] from total mass [kg], BMI and gender."""
    bmi = mass / height**2
    if gender == "male":
        return 9270.0 * mass / (6680.0 + 216.0 * bmi)
    assert gender == "female", gender
    return 9270.0 * mass / (8780.0 + 244.0 * bmi)


def _subtree_mass(mass):
    """m_J: each body's mass plus its descendants', (N, B), summed here from the parent table (children come
    after their parent in BODY_NAMES)."""
    out = np.array(mass, dtype=np.float64)
    for b in range(skeleton.BODY_COUNT - 1, 0, -1):
        out[:, skeleton.BODY_PARENTS[b]] += out[:, b]
    return out


@pytest.fixture(scope="module")
def muscle_env():
    """Defaults (muscle strength, free timing) without muscle quality. No early termination, fixed start phase 0."""
    return make_env(BODIES, "walk", EnvConfig(num_envs=3, early_termination=False, random_start=False),
                    control_cfg=ControlConfig(strength_bmi_loss={}), device="cpu")


@pytest.fixture(scope="module")
def similar_env():
    """The earlier strength model and clock on base and large_1."""
    return make_env(BODIES[:2], "walk", EnvConfig(num_envs=2, early_termination=False, random_start=False,
                                                  timing="similar"),
                    control_cfg=ControlConfig(strength="similar"), device="cpu")


def test_muscle_limits_are_strength_per_ffm_times_the_janmahasatian_ffm(muscle_env):
    """τ_max = s_J · FFM per joint. Measured here: base (male, 70.0 kg, 1.753 m, BMI 22.8) FFM 55.9 kg, knee
    2.18 · 55.9 = 122.0 N m; large_1 (female, 100 kg, 1.654 m, BMI 36.5) FFM 52.4 kg, knee 114.2 N m; large_2
    (male, 125 kg, 1.884 m, BMI 35.2) FFM 81.1 kg, knee 176.8 N m."""
    bodies = muscle_env.bodies
    assert list(bodies.names) == BODIES and list(bodies.gender) == ["male", "female", "male"]
    limit = muscle_env.control.torque_limit.numpy()
    assert limit.shape == (3, skeleton.BODY_COUNT)
    mass, height = bodies.mass.sum(axis=1), bodies.height()
    np.testing.assert_allclose(mass, [70.0, 100.0, 125.0], atol=0.1)  # the presets' masses
    for i in range(3):
        ffm = _ffm(mass[i], height[i], bodies.gender[i])
        for b, name in enumerate(skeleton.BODY_NAMES):
            joint = STRENGTH[name]
            want = 0.0 if joint is None else DEFAULT_STRENGTH_PER_FFM[joint] * ffm
            assert limit[i, b] == pytest.approx(want, rel=1e-5), (bodies.names[i], name)
    knee = skeleton.BODY_NAMES.index("left_knee")
    np.testing.assert_allclose(limit[:, knee], [122.0, 114.2, 176.8], rtol=2e-3)


def test_heavy_bodies_are_weaker_per_kg_and_stronger_in_absolute_terms(muscle_env):
    """Obese adults are 14-31 % weaker per kg of body mass at the knee (the literature's range, docs/SIM.md):
    large_1's knee limit per kg is at least 14 % below base's (here 1.142 vs 1.742 N m/kg, 34 % below), while
    large_2's absolute knee limit (176.8 N m) exceeds base's (122.0 N m)."""
    limit = muscle_env.control.torque_limit.numpy()
    mass = muscle_env.bodies.mass.sum(axis=1)
    for name in ("left_knee", "right_knee"):
        knee = skeleton.BODY_NAMES.index(name)
        per_kg = limit[:, knee] / mass
        assert per_kg[1] <= 0.86 * per_kg[0], per_kg
        assert limit[2, knee] > limit[0, knee] > 0.0


def test_similar_strength_keeps_the_gain_table_limits_scaled_by_subtree_mass(similar_env):
    """``control.strength=similar``: τ_max = the base body's table limit × m_J / m_J(base); env 0 is the base
    body itself (ratio 1: the table), large_1's knee 400 × its shank-and-foot mass over base's."""
    limit = similar_env.control.torque_limit.numpy()
    subtree = _subtree_mass(similar_env.bodies.mass)
    base_subtree = _subtree_mass(similar_env.base_body.mass)[0]
    np.testing.assert_allclose(subtree[0], base_subtree, rtol=1e-6)  # env 0 is the base body
    for i in range(2):
        for b, name in enumerate(skeleton.BODY_NAMES):
            joint = STRENGTH[name]
            want = 0.0 if joint is None else OLD_LIMIT[joint] * subtree[i, b] / base_subtree[b]
            assert limit[i, b] == pytest.approx(want, rel=1e-5), (similar_env.bodies.names[i], name)
    knee = skeleton.BODY_NAMES.index("left_knee")
    assert limit[0, knee] == pytest.approx(400.0)
    # large_1's shank and foot are 1.108 times base's (measured): 443.3 N m, against 114.2 N m from its muscle.
    assert limit[1, knee] == pytest.approx(443.3, rel=1e-3)


def test_free_timing_adds_one_action(muscle_env, similar_env):
    """51 joint-offset actions (the shipped policies' size); the free timing's clip rate is one more."""
    assert similar_env.num_actions == 51
    assert muscle_env.num_actions == similar_env.num_actions + 1 == 52


def test_free_timing_plays_the_clip_at_the_chosen_rate(muscle_env):
    """A constant last action a = −0.5 (the joints at zero): ρ = 1 + 0.3·(−0.5) = 0.85. After k steps without
    resets the clip time is k·ρ·dt (summed here in float32, as the kernel does); the next-frame reference is
    the clip's at t + ρ·dt with velocities ×ρ; the timing column is exp(−4.7 (ρ − 1)²) = 0.89965 and the
    imitation term is the weighted sum of its four parts times it. A reset puts ρ back to 1."""
    env = muscle_env
    env.reset()
    np.testing.assert_array_equal(env.ref_time.numpy(), 0.0)  # random_start off: clip time 0
    np.testing.assert_array_equal(env.rate.numpy(), 1.0)
    actions = torch.zeros(env.num_envs, env.num_actions)
    actions[:, -1] = -0.5
    rho = f32(1.0) + f32(0.3) * f32(-0.5)
    assert rho == pytest.approx(0.85)
    want_time = np.zeros(env.num_envs, f32)
    k = 6
    for _ in range(k):
        _, _, dones, _ = env.step(actions)
        assert not dones.any()
        want_time = (want_time + rho * f32(env.frame_dt)).astype(f32)
    np.testing.assert_allclose(env.rate.numpy(), rho, rtol=1e-7)
    times = env.ref_time.numpy()
    np.testing.assert_allclose(times, want_time, rtol=1e-6)
    assert times[0] == pytest.approx(k * 0.85 / 60.0, rel=1e-5)  # 0.085 s, not the clip clock's 0.1 s
    assert env.episode_length.numpy().tolist() == [k] * env.num_envs

    # The next-frame reference: the clip at t + ρ·dt, its joint angular velocities ×ρ.
    got = env.ref_next.joint_ang_vel.numpy()
    for i in range(env.num_envs):
        ref = env.reference.evaluate_times([times[i] + rho * f32(env.frame_dt)], body=i)
        want = rho * ref["joint_ang_vel"][0]
        assert np.abs(want).max() > 1.0  # ≈ 5 rad/s at the walk's start: far from zero
        np.testing.assert_allclose(got[i], want, rtol=1e-4, atol=1e-4)
        # ×ρ is not ×1: 15 % of several rad/s, far above the tolerance.
        assert np.abs(got[i] - ref["joint_ang_vel"][0]).max() > 0.1
        np.testing.assert_allclose(env.ref_next.body_pos.numpy()[i], ref["body_pos"][0], atol=1e-4)

    terms = env.terms_t.numpy()
    column = {name: REWARD_TERMS.index(name) for name in REWARD_TERMS}
    assert len(REWARD_TERMS) == 9 and REWARD_TERMS[-1] == "timing"
    # The timing cost scaled by 1 − θ (reward.timing_theta, the default): base (θ 0) pays the full 0.89965.
    theta = np.asarray(env.theta_np, dtype=float)
    assert theta[0] == 0.0 and (theta[1:] > 0.3).all()
    timing = np.exp(-4.7 * (1.0 - theta) * (0.85 - 1.0) ** 2)
    np.testing.assert_allclose(terms[:, column["timing"]], timing, rtol=1e-5)
    assert terms[0, column["timing"]] == pytest.approx(0.89965, rel=1e-4)
    weights = np.array([0.65, 0.1, 0.15, 0.1])
    parts = terms[:, [column["pose"], column["velocity"], column["end_effector"], column["com"]]]
    np.testing.assert_allclose(terms[:, column["imitation"]], parts @ weights * timing, rtol=1e-5)

    env.reset()
    np.testing.assert_array_equal(env.rate.numpy(), 1.0)


def test_similar_timing_keeps_the_clip_clock(similar_env):
    """``env.timing=similar``: k steps advance the clip by k·dt (ρ = 1), the timing factor is 1."""
    env = similar_env
    env.reset()
    k = 3
    for _ in range(k):
        env.step(torch.zeros(env.num_envs, env.num_actions))
    np.testing.assert_allclose(env.ref_time.numpy(), k / 60.0, rtol=1e-5)
    np.testing.assert_array_equal(env.terms_t.numpy()[:, REWARD_TERMS.index("timing")], 1.0)


# ------------------------------------------------------------------ config


def _compose(overrides):
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name="config", overrides=overrides)


MUSCLE = {"control.strength": "muscle", "reward.energy": "effort", "reward.feet": "heading",
          "reward.theta_mode": "need", "env.timing": "free", "body.thigh_tissue": 0.003,
          "body.straighten_legs": True, "body.rest_overlap": "per_body"}
SIMILAR = {"control.strength": "similar", "reward.energy": "similar", "reward.feet": "similar",
           "reward.theta_mode": "similar", "env.timing": "similar", "body.thigh_tissue": 0.0,
           "body.straighten_legs": False, "body.rest_overlap": "batch"}


def _value(cfg, dotted):
    group, key = dotted.split(".")
    return cfg[group][key]


@pytest.mark.parametrize("extra, want", [([], MUSCLE), (["physiology=similar"], SIMILAR)],
                         ids=["default", "similar"])
def test_physiology_group_sets_every_switch(extra, want):
    cfg = _compose(["+experiment=population", "train.device=cpu", *extra])
    validate_config(cfg)
    assert {key: _value(cfg, key) for key in want} == want
    s = run_settings(cfg)
    assert s.control.strength == want["control.strength"]
    assert s.env.timing == want["env.timing"]
    assert s.reward.energy == want["reward.energy"]


@pytest.mark.parametrize("override, field", [
    ("env.timing=bogus", "env.timing"),
    ("env.rate_range=[1.2,1.5]", "env.rate_range"),
    ("env.rate_range=[0.7,0.9]", "env.rate_range"),
    ("env.rate_scale=0", "env.rate_scale"),
    ("control.strength=fat", "control.strength"),
    ("reward.energy=paper", "reward.energy"),
    ("reward.feet=world", "reward.feet"),
    ("reward.theta_mode=distance", "reward.theta_mode"),
    ("body.rest_overlap=none", "body.rest_overlap"),
])
def test_bad_physiology_values_are_refused_naming_the_field(override, field):
    cfg = _compose(["+experiment=population", "train.device=cpu", override])
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        validate_config(cfg)


def test_negative_strength_per_ffm_is_refused_naming_the_joint():
    """The rule of ``control.strength_per_ffm`` and the runtime table both refuse s_knee = −1."""
    with pytest.raises(ConfigError, match=r"control\.strength_per_ffm\.knee"):
        RULES["control"]["strength_per_ffm"]("control.strength_per_ffm", {"knee": -1.0})
    RULES["control"]["strength_per_ffm"]("control.strength_per_ffm", {"knee": 2.5})  # a valid entry passes
    with pytest.raises(ConfigError, match=r"control\.strength_per_ffm\.knee"):
        ControlConfig(strength_per_ffm={"knee": -1.0}).strength_table()
    assert ControlConfig(strength_per_ffm={"knee": 2.5}).strength_table()["knee"] == 2.5
    with pytest.raises(ConfigError, match=r"control\.strength_per_ffm.*tail"):
        ControlConfig(strength_per_ffm={"tail": 1.0}).strength_table()
    with pytest.raises(ConfigError, match=r"env\.timing"):
        make_env(["base"], "walk", EnvConfig(num_envs=1, timing="bogus"), device="cpu")


def test_strength_per_ffm_can_be_set_from_the_command_line():
    """One joint's s_J is a plain override; a value out of range is refused naming the field."""
    cfg = _compose(["train.device=cpu", "control.strength_per_ffm.knee=2.5"])
    assert cfg.control.strength_per_ffm.knee == 2.5 and cfg.control.strength_per_ffm.hip == pytest.approx(3.163)
    for bad in ("-1", "0"):
        cfg = _compose(["train.device=cpu", f"control.strength_per_ffm.knee={bad}"])
        with pytest.raises(ConfigError, match=r"control\.strength_per_ffm\.knee"):
            validate_config(cfg)


def test_muscle_quality_lowers_the_limits_of_heavy_bodies_only():
    """``control.strength_bmi_loss``: τ_max = s_J · q_J · FFM with q_J = max(0.5, 1 − loss_J · max(0, BMI − 25)),
    the FFM written out here (Janmahasatian); base (BMI 22.8) keeps every limit, large_1 (BMI 36.5) loses
    16 % × 11.5 at the knee and nothing at the shoulder; a huge loss stops at half."""
    control = ControlConfig(strength_bmi_loss={"knee": 0.016, "hip": 0.5})
    env = make_env(BODIES, "walk", EnvConfig(num_envs=3, early_termination=False, random_start=False),
                   control_cfg=control, device="cpu")
    limit = env.control.torque_limit.numpy()
    bodies = env.bodies
    mass, height = bodies.mass.sum(axis=1), bodies.height()
    for i in range(3):
        ffm = _ffm(mass[i], height[i], bodies.gender[i])
        excess = max(0.0, mass[i] / height[i] ** 2 - 25.0)
        for b, name in enumerate(skeleton.BODY_NAMES):
            joint = STRENGTH[name]
            if joint is None:
                continue
            quality = {"knee": max(0.5, 1.0 - 0.016 * excess), "hip": max(0.5, 1.0 - 0.5 * excess)}.get(joint, 1.0)
            assert limit[i, b] == pytest.approx(DEFAULT_STRENGTH_PER_FFM[joint] * ffm * quality, rel=1e-5), \
                (bodies.names[i], name)
    knee, hip = skeleton.BODY_NAMES.index("left_knee"), skeleton.BODY_NAMES.index("left_hip")
    assert limit[1, knee] == pytest.approx(114.2 * (1.0 - 0.016 * 11.5), rel=5e-3)
    assert limit[1, hip] == pytest.approx(0.5 * DEFAULT_STRENGTH_PER_FFM["hip"] * _ffm(mass[1], height[1], "female"),
                                          rel=1e-5)


def test_shape_physiology_switches_on_its_parts():
    """``physiology=shape``: the muscle switches plus hip abduction, muscle quality, effort per metre, a timing
    cost relaxed by θ; each is validated and reaches the runtime settings."""
    cfg = _compose(["+experiment=range", "physiology=shape", "train.device=cpu"])
    validate_config(cfg)
    assert {key: _value(cfg, key) for key in MUSCLE} == MUSCLE
    s = run_settings(cfg)
    assert cfg.body.hip_abduction > 0 and cfg.body.random_space == "height_bmi"
    assert s.control.strength_bmi_loss["knee"] > 0
    assert s.reward.effort_per == "metre" and s.reward.timing_theta is True
