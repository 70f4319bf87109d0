"""The bounds the command line had and the API lacked (issue 38): a learner's config fields whose large values
broke the first updates, empty critics, joint action spaces too large to enumerate, NaN in an IQM and seeds
that are not integers. Each is refused with a ValueError naming the field and its range; the values at each
bound still train."""
import math

import numpy as np
import pytest

import agents
import claims
import optimum


@pytest.mark.parametrize("field,allowed", [
    ("epsilon", r"> 0 and <= 1000"), ("epsilon_mean", r"> 0 and <= 1000"),
    ("epsilon_std", r"> 0 and <= 1000"), ("epsilon_policy", r"> 0 and <= 1000"),
    ("init_alpha_mean_param", r">= -1e\+06 and <= 1e\+06"),
    ("init_alpha_std_param", r">= -1e\+06 and <= 1e\+06"),
    ("init_eta_param", r">= -1e\+06 and <= 1e\+06"),
    ("init_scale", r"> 0 and <= 100"), ("min_scale", r"> 0 and <= 100"), ("sigma", r">= 0 and <= 100"),
    ("clip_norm", r"> 0 and <= 1e\+06"),
])
def test_learner_fields_at_1e300_are_refused_by_the_config_check(field, allowed):
    """They passed the check and ended in NonFiniteError at update 1 or 2 (epsilon_mean, init_scale,
    init_alpha_mean_param), or meant nothing (clip_norm = 1e300 never clips)."""
    with pytest.raises(ValueError, match=rf"LearnerConfig\(dmpo\)\.{field} must be a finite number "
                                         rf"{allowed}, got 1e\+300"):
        agents.make_learner("dmpo", 3, 2, **{field: 1e300})


EDGES = {"epsilon": agents.MAX_KL, "epsilon_mean": agents.MAX_KL, "epsilon_std": agents.MAX_KL,
         "epsilon_policy": agents.MAX_KL, "init_alpha_mean_param": agents.MAX_DUAL_PARAM,
         "init_alpha_std_param": -agents.MAX_DUAL_PARAM, "init_eta_param": agents.MAX_DUAL_PARAM,
         "init_scale": agents.MAX_STD, "min_scale": agents.MAX_STD, "sigma": agents.MAX_STD,
         "clip_norm": agents.MAX_CLIP_NORM}


@pytest.mark.parametrize("preset", ["ddpg", "dmpo", "dmpo_discrete"])
def test_every_bound_itself_trains(preset):
    """The largest value each bound allows, all at once, gives finite updates (no NonFiniteError)."""
    learner = agents.make_learner(preset, 3, (4, 3) if preset == "dmpo_discrete" else 2, batch_size=8,
                                  min_replay=8, **EDGES)
    rng = np.random.default_rng(0)
    for _ in range(4):
        obs = rng.normal(size=(16, 3)).astype(np.float32)
        learner.observe(obs, learner.act(obs, True), rng.normal(size=16), np.full(16, 0.9), obs)
        stats = learner.update()
    assert all(np.isfinite(v).all() for v in stats.values())


@pytest.mark.parametrize("preset", ["ddpg", "d4pg", "dmpo", "dmpo_discrete"])
def test_a_critic_without_hidden_layers_is_refused(preset):
    """critic_hidden=() built a learner whose first update raised IndexError."""
    with pytest.raises(ValueError, match=r"critic_hidden must be a tuple of integer layer widths in 1..4096, "
                                         r"1..32 of them, got \(\)"):
        agents.make_learner(preset, 3, 2, critic_hidden=())
    with pytest.raises(ValueError, match=r"policy_hidden .* 0..32 of them"):
        agents.make_learner(preset, 3, 2, policy_hidden=(8,) * 33)
    assert agents.make_learner(preset, 3, 2, policy_hidden=()).config.policy_hidden == ()


def test_a_joint_action_space_too_large_to_enumerate_is_refused():
    """Heads whose product is 3.5e12 ended in a MemoryError; the largest HLA of hvac_hrl (64 x 48) fits."""
    with pytest.raises(ValueError, match=r"action_dim must have a product of head sizes .* <= 4096, got "
                                         r"\(1000, 1000, 1000, 3500\) \(3,500,000,000,000\)"):
        agents.make_learner("dmpo_discrete", 3, (1000, 1000, 1000, 3500))
    assert agents.make_learner("dmpo_discrete", 3, (64, 48), critic_hidden=(8,)).num_joint == 3072


def test_iqm_refuses_nan_unless_it_marks_a_missing_value():
    """iqm([nan, 1, 3]) returned 2.0: a NaN left out without a word."""
    assert claims.iqm([0, 1, 2, 3, 4, 5, 6, 100]) == 3.5
    for values in ([math.nan, 1.0, 3.0], [1.0, math.inf], np.array([[1.0, -math.inf]])):
        with pytest.raises(ValueError, match="iqm: values must be finite numbers"):
            claims.iqm(values)
    assert claims.iqm([math.nan, 1.0, 3.0], nan_is_missing=True) == 2.0
    assert math.isnan(claims.iqm([math.nan], nan_is_missing=True))
    with pytest.raises(ValueError, match="iqm: values must be finite numbers, got 1 infinities"):
        claims.iqm([math.nan, math.inf], nan_is_missing=True)


def test_summarise_leaves_out_the_nan_of_a_metric_without_a_value():
    """avg_chiller_off_time_h is NaN in an episode where no chiller was ever off: summarise's IQM leaves it
    out, as its mean does."""
    matrices = {"hbp": {"avg_chiller_off_time_h": np.array([[1.0, math.nan, 3.0, 5.0]])}}
    stats = claims.summarise(matrices)["hbp"]["avg_chiller_off_time_h"]
    assert stats["iqm"] == 3.0 and stats["mean"] == 3.0


@pytest.mark.parametrize("call", [optimum.return_upper_bound, optimum.best_schedule_return])
@pytest.mark.parametrize("seeds", [[1.5], "12", 7, [-2]])
def test_the_optimum_takes_integer_seeds_only(call, seeds):
    """seeds=[1.5] computed seed 1's optimum."""
    with pytest.raises(ValueError, match=r"seeds must be a non-empty sequence \(list, tuple, range\) of "
                                         r"integers >= 0"):
        call(seeds)
