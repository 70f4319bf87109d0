"""The ``sac`` preset (Haarnoja et al., 2018, "Soft Actor-Critic Algorithms and Applications",
arXiv:1812.05905; equation numbers are that paper's): its losses against a plain-form oracle written here,
its gradients by centred finite differences in float64, determinism and checkpoints. It learns the small
problems the other presets learn in tests/test_agents.py (the contextual bandit and the point mass).

The oracle below uses only the learner's weights: its networks are NumPy matrix products and ReLUs written
out, its log-probability the textbook change of variables (eq. 21), its losses eq. 5, 9 and 18 as printed,
none of agents.py's forward or loss functions.
"""
import math

import numpy as np
import pytest
from test_agents import _trained
from test_agents_grad import check

import agents

SMALL = dict(critic_hidden=(8, 8), policy_hidden=(8, 8), batch_size=16, min_replay=16, dtype="float64")
O, A, B = 5, 2, 16  # noqa: E741  (observation size, action size, batch: the agents.py docstring's names)


# ---------------------------------------------------------------------------
# The plain forms (the oracle)
# ---------------------------------------------------------------------------
def plain_relu_net(net, x):
    """Linear -> ReLU for every hidden layer, then a linear head: the SAC paper's MLP (Table 1)."""
    layers = (len(net.sizes) - 1)
    for i in range(layers):
        x = x @ net.params[f"W{i}"] + net.params[f"b{i}"]
        if i < layers - 1:
            x = np.maximum(x, 0.0)
    return x


def plain_policy_sample(learner, obs, noise):
    """a = tanh(u), u ~ N(mean, std) drawn as mean + std eps; log pi(a|s) = log N(u) - sum log(1 - a^2)."""
    raw = plain_relu_net(learner.policy, obs)
    mean, log_std = raw[:, :A], np.clip(raw[:, A:], -20.0, 2.0)
    std = np.exp(log_std)
    u = mean + std * noise
    log_normal = -0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    a = np.tanh(u)
    return a, np.sum(log_normal - np.log(1.0 - a ** 2), axis=1)


def plain_q(net, obs, action):
    return plain_relu_net(net, np.concatenate([obs, action], axis=1))[:, 0]


def plain_critic_loss(learner, obs, action, reward, discount, next_obs, next_noise):
    """Eq. 5 for both critics, y = r + d (min_i Q_i'(s', a') - alpha log pi(a'|s')) (eq. 3, section 6)."""
    alpha = np.exp(learner.duals["log_alpha"][0])
    next_a, next_log_pi = plain_policy_sample(learner, next_obs, next_noise)
    soft_value = np.minimum(plain_q(learner.critic_target, next_obs, next_a),
                            plain_q(learner.critic2_target, next_obs, next_a)) - alpha * next_log_pi
    y = reward + discount * soft_value
    return sum(0.5 * np.mean((plain_q(net, obs, action) - y) ** 2)
               for net in (learner.critic, learner.critic2))


def plain_policy_and_temperature(learner, obs, noise):
    """Eq. 9 through the smaller critic, eq. 18 in log alpha (target entropy -A), the entropy estimate."""
    log_alpha = learner.duals["log_alpha"][0]
    a, log_pi = plain_policy_sample(learner, obs, noise)
    q = np.minimum(plain_q(learner.critic, obs, a), plain_q(learner.critic2, obs, a))
    return (np.mean(np.exp(log_alpha) * log_pi - q), np.mean(-log_alpha * (log_pi - A)), -np.mean(log_pi))


def _learner(seed=0, **overrides):
    learner = agents.make_learner("sac", O, A, seed=seed, **dict(SMALL, **overrides))
    learner.duals["log_alpha"][:] = -0.7            # away from 0, so that alpha's factor is tested
    for net in (learner.critic_target, learner.critic2_target):
        net.flat[...] += 0.05 * np.random.default_rng(seed).normal(size=net.flat.shape)   # targets differ
    return learner


def _batch(rng):
    action = rng.uniform(-0.95, 0.95, (B, A))
    return (rng.normal(size=(B, O)), action, rng.normal(size=B), np.where(rng.random(B) < 0.2, 0.0, 0.99),
            rng.normal(size=(B, O)))


# ---------------------------------------------------------------------------
# Losses against the oracle
# ---------------------------------------------------------------------------
def test_sac_losses_are_the_plain_ones():
    rng = np.random.default_rng(1)
    learner = _learner()
    batch, next_noise, noise = _batch(rng), rng.normal(size=(B, A)), rng.normal(size=(B, A))
    stats = learner.sac_critic_losses(*batch, next_noise)[0]
    assert math.isclose(stats["critic_loss"], plain_critic_loss(learner, *batch, next_noise), rel_tol=1e-12)
    stats = learner.sac_policy_losses(batch[0], noise)[0]
    policy, temperature, entropy = plain_policy_and_temperature(learner, batch[0], noise)
    assert math.isclose(stats["policy_loss"], policy, rel_tol=1e-12)
    assert math.isclose(stats["temperature_loss"], temperature, rel_tol=1e-12)
    assert math.isclose(stats["entropy"], entropy, rel_tol=1e-12)
    assert math.isclose(stats["temperature"], math.exp(-0.7), rel_tol=1e-15)


@pytest.fixture
def recorded_noise(monkeypatch):
    """The normal samples the learner's update draws (agents.standard_normal), to give the oracle the same."""
    drawn = []
    real = agents.standard_normal

    def recording(rng, shape, dtype=np.float32):
        drawn.append(real(rng, shape, dtype))
        return drawn[-1]
    monkeypatch.setattr(agents, "standard_normal", recording)
    return drawn


def test_an_update_is_the_plain_losses_on_its_batch_and_noise(recorded_noise):
    """update() draws its batch and the normals itself: eps at s' first, then at s, one (2, B, A) draw."""
    rng = np.random.default_rng(2)
    learner = _learner()
    obs = rng.normal(size=(64, O))
    learner.observe(obs, learner.act(obs, explore=True), rng.normal(size=64),
                    np.where(rng.random(64) < 0.2, 0.0, 0.99), rng.normal(size=(64, O)))
    sampled, sample = [], learner.replay.sample
    learner.replay.sample = lambda *args: sampled.append(sample(*args)) or sampled[-1]
    before = agents.learner_from_state(learner.state_dict(), "copy")   # the weights the step starts from:
    for online, target in ((before.critic, before.critic_target), (before.critic2, before.critic2_target)):
        target.flat[...] = (1 - 0.005) * target.flat + 0.005 * online.flat   # the targets moved first (tau)
    stats = learner.update()
    (batch,), (noise,) = sampled, recorded_noise
    assert noise.shape == (2, B, A)
    assert math.isclose(stats["critic_loss"], plain_critic_loss(before, *batch, noise[0]), rel_tol=1e-12)
    assert math.isclose(stats["policy_loss"], plain_policy_and_temperature(before, batch[0], noise[1])[0],
                        rel_tol=1e-12)


def test_the_log_probability_is_finite_where_one_minus_tanh_squared_underflows():
    """u = +-30: 1 - tanh(u)^2 is 0 in float32 (and 1e-26 in float64); log(1 - tanh^2 u) = 2 (log 2 - |u|
    - log(1 + e^{-2|u|})) stays exact."""
    mean = np.array([[30.0, -30.0], [0.3, -1.2]], np.float32)
    log_std, noise = np.zeros_like(mean), np.zeros_like(mean)
    a, log_pi, _ = agents.squashed_gaussian_forward(mean, log_std, noise)
    assert np.isfinite(log_pi).all() and (np.abs(a) <= 1.0).all()
    u = mean.astype(np.float64)
    log_det = 2.0 * (np.log(2.0) - np.abs(u) - np.log1p(np.exp(-2 * np.abs(u))))    # log(1 - tanh(u)^2)
    exact = np.sum(-0.5 * np.log(2 * np.pi) - log_det, axis=1)
    np.testing.assert_allclose(log_pi, exact, rtol=1e-5)


# ---------------------------------------------------------------------------
# Gradients by centred finite differences (float64)
# ---------------------------------------------------------------------------
def test_squashed_gaussian_gradients():
    rng = np.random.default_rng(3)
    mean, log_std, noise = rng.normal(size=(6, 3)), rng.uniform(-1, 0.5, (6, 3)), rng.normal(size=(6, 3))
    w_a, w_log_pi = rng.normal(size=(6, 3)), rng.normal(size=6)

    def f():
        a, log_pi, _ = agents.squashed_gaussian_forward(mean, log_std, noise)
        return float(np.sum(w_a * a) + np.sum(w_log_pi * log_pi))
    cache = agents.squashed_gaussian_forward(mean, log_std, noise)[2]
    d_mean, d_log_std = agents.squashed_gaussian_backward(w_a, w_log_pi, cache)
    check(d_mean, f, mean)
    check(d_log_std, f, log_std)


def test_the_two_critics_gradients_are_the_plain_losses():
    rng = np.random.default_rng(4)
    learner = _learner()
    batch, next_noise = _batch(rng), rng.normal(size=(B, A))
    _, grads1, grads2 = learner.sac_critic_losses(*batch, next_noise)
    for net, grads in ((learner.critic, grads1), (learner.critic2, grads2)):
        for key in net.params:
            check(grads[key], lambda: plain_critic_loss(learner, *batch, next_noise), net.params[key])


def test_the_policy_and_temperature_gradients_are_the_plain_losses():
    """Reparameterised through both critics (the smaller per row) and the squashed Gaussian; some log
    stds pushed past the clip, where no gradient flows; the temperature's gradient in log alpha."""
    rng = np.random.default_rng(5)
    learner = _learner()
    head = f"b{len(learner.policy.sizes) - 2}"
    learner.policy.params[head][A:] = [2.04, -0.4]           # rows on both sides of the log std's clip at 2
    # small eps: at std e^2 = 7.4 a unit eps saturates tanh, where the plain log(1 - a^2) loses its digits
    obs, noise = rng.normal(size=(B, O)), 0.2 * rng.normal(size=(B, A))
    _, policy_grads, dual_grads = learner.sac_policy_losses(obs, noise)
    for key in learner.policy.params:
        check(policy_grads[key], lambda: plain_policy_and_temperature(learner, obs, noise)[0],
              learner.policy.params[key])
    check(dual_grads["log_alpha"], lambda: plain_policy_and_temperature(learner, obs, noise)[1],
          learner.duals["log_alpha"])
    raw = plain_relu_net(learner.policy, obs)
    assert (raw[:, A] > 2.0).any() and (raw[:, A] < 2.0).any()       # both sides of the clip are in the batch


def test_the_min_sends_each_rows_gradient_to_its_smaller_critic():
    q1, q2 = np.array([1.0, 3.0, 2.0]), np.array([2.0, 0.5, 2.0])
    loss, d_log_pi, d_q1, d_q2 = agents.sac_policy_loss(np.array([0.1, -0.2, 0.3]), q1, q2, 0.5)
    assert math.isclose(loss, np.mean(0.5 * np.array([0.1, -0.2, 0.3]) - np.array([1.0, 0.5, 2.0])))
    np.testing.assert_array_equal(d_q1 * 3, [-1.0, 0.0, -1.0])          # a tie goes to the first
    np.testing.assert_array_equal(d_q2 * 3, [0.0, -1.0, 0.0])
    np.testing.assert_allclose(d_log_pi, 0.5 / 3)


# ---------------------------------------------------------------------------
# Targets, temperature, configuration
# ---------------------------------------------------------------------------
def test_targets_follow_by_polyak_averaging_and_a_tau_of_one_is_a_copy():
    rng = np.random.default_rng(6)
    online, target = (agents.MLP((3, 4, 1), rng, layer_norm=False, activation="relu", dtype=np.float64)
                      for _ in range(2))
    before = target.flat.copy()
    target.average_from(online, 0.005)
    np.testing.assert_allclose(target.flat, 0.995 * before + 0.005 * online.flat, rtol=1e-14)
    target.average_from(online, 1.0)
    np.testing.assert_array_equal(target.flat, online.flat)
    learner = agents.make_learner("sac", O, A)
    assert (learner.config.tau, learner.config.target_period, learner.config.n_step) == (0.005, 1, 1)
    assert learner.targets == (("critic", "critic_target"), ("critic2", "critic2_target"))
    assert not hasattr(learner, "policy_target")


def test_alpha_rises_below_the_target_entropy_and_falls_above():
    """L = -log_alpha (log pi + H_target), H_target = -A: its gradient is the entropy's gap to the target."""
    assert agents.sac_temperature_loss(0.0, np.array([3.0, 5.0]), -2.0)[1] < 0       # entropy -4 < -2: up
    assert agents.sac_temperature_loss(0.0, np.array([-1.0, 1.0]), -2.0)[1] > 0      # entropy 0 > -2: down
    assert agents.sac_temperature_loss(0.3, np.array([1.0, 3.0]), -2.0) == (pytest.approx(0.0), 0.0)


def test_sac_needs_a_scalar_critic_and_tau_in_zero_one():
    with pytest.raises(ValueError, match=r"critic must be 'scalar' for policy='sac'"):
        agents.make_learner("sac", O, A, critic="categorical")
    for tau in (0.0, 1.5, math.nan):
        with pytest.raises(ValueError, match=r"tau"):
            agents.make_learner("sac", O, A, tau=tau)


# ---------------------------------------------------------------------------
# Determinism and checkpoints
# ---------------------------------------------------------------------------
def test_same_seed_same_weights_bit_for_bit():
    a, b, c = _trained("sac", 2, 7), _trained("sac", 2, 7), _trained("sac", 2, 8)
    for net in a.networks:
        np.testing.assert_array_equal(getattr(a, net).flat, getattr(b, net).flat)
    np.testing.assert_array_equal(a.duals.flat, b.duals.flat)
    assert not np.array_equal(a.policy.flat, c.policy.flat)
    assert a.duals["log_alpha"][0] != 0.0                       # the temperature learned


def test_a_saved_sac_learner_acts_and_learns_on_as_the_original(tmp_path):
    learner = _trained("sac", 2, 5)
    learner.save(str(tmp_path / "sac.npz"))
    loaded = agents.load_learner(str(tmp_path / "sac.npz"))
    obs = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_array_equal(loaded.act(obs, explore=False), learner.act(obs, explore=False))
    np.testing.assert_array_equal(loaded.act(obs, explore=True), learner.act(obs, explore=True))
    loaded.replay = learner.replay                             # replay is not saved; give it the same
    assert loaded.update() == learner.update()
    assert {"critic2.W0", "critic2_target.W0", "critic2_opt.t", "dual.log_alpha"} <= set(learner.state_dict())
