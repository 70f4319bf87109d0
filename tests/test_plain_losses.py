"""The learner's losses written plainly, top to bottom, one line per equation: the oracle its fast forms are
tested against (docs/TUTORIAL.md, Step 5).

agents.Learner computes each update with forms chosen for speed: the target critic on N sampled actions
without caches and with its layer norm folded into the first layer (``_critic_tiled``), the softmax over
atoms as matrix-vector sums (``softmax_terms``, ``categorical_mixture``), Box-Muller normals
(``standard_normal``), the HLA critic's head applied to the taken action only. Here every step is the
textbook one: forward passes of the networks one sample at a time, probabilities by exp / sum, C51's
projection by its hat-function formula, MPO's E-step, M-step and dual losses as in Abdolmaleki et al.
(2018). Nothing here is used by the project; the tests check that the learner's losses on the same batch
and the same sampled noise are these.
"""
import math

import numpy as np
import pytest

import agents


# ---------------------------------------------------------------------------
# The plain forms
# ---------------------------------------------------------------------------
def plain_softmax(logits):
    e = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def plain_net(net, x):
    """An MLP's output, the plain forward pass (no folded layer norm, no tiling)."""
    return net.forward(x)[0]


def plain_projection(atoms, probs, rewards, discounts):
    """C51: each atom z_j moved to clip(r + d z_j) gives atom z_i the share max(0, 1 - |z'_j - z_i| / dz)."""
    dz = atoms[1] - atoms[0]
    moved = np.clip(rewards[:, None] + discounts[:, None] * atoms[None, :], atoms[0], atoms[-1])    # (B, K)
    share = np.maximum(0.0, 1.0 - np.abs(moved[:, :, None] - atoms[None, None, :]) / dz)           # (B, K, K)
    return np.einsum("bj,bji->bi", probs, share)


def plain_critic_target(learner, reward, discount, next_obs, noise):
    """The distribution r + d Z(s', a'), a' ~ pi_target(s') (N samples, each clipped to [-1, 1] for the
    critic), Z averaged over the samples, projected on the atoms; and the samples' Q and the target policy."""
    raw = plain_net(learner.policy_target, next_obs)
    A = learner.action_size
    mean, std = raw[:, :A], np.logaddexp(0.0, raw[:, A:]) * learner._gauss_scale + learner.config.min_scale
    samples = mean[None] + std[None] * noise                                          # (N, B, A)
    probs = np.stack([plain_softmax(plain_net(learner.critic_target,
                                              np.concatenate([next_obs, np.clip(a, -1, 1)], axis=1)))
                      for a in samples])                                              # (N, B, K)
    q = probs @ learner.atoms                                                         # (N, B)
    target = plain_projection(learner.atoms, probs.mean(axis=0), reward, discount)
    return target, q, samples, mean, std


def plain_cross_entropy(logits, target):
    """The critic's loss: -mean_b sum_k target_k log softmax(logits)_k."""
    return -np.mean(np.sum(target * np.log(plain_softmax(logits)), axis=1))


def gaussian_log_density(a, mean, std):
    return -0.5 * ((a - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)


def plain_gaussian_mpo(learner, obs, samples, q, target_mean, target_std):
    """MPO for a diagonal Gaussian (Abdolmaleki et al., 2018): E-step weights, the temperature's dual, the
    decoupled M-step with its KL terms, the multipliers' losses; returns the learner's stats' values."""
    cfg, A = learner.config, learner.action_size
    eta = np.logaddexp(0.0, learner.duals["temperature_param"][0]) + agents.DUAL_EPSILON
    alpha_mean = np.logaddexp(0.0, learner.duals["alpha_mean_param"]) + agents.DUAL_EPSILON
    alpha_std = np.logaddexp(0.0, learner.duals["alpha_std_param"]) + agents.DUAL_EPSILON
    weights = plain_softmax((q / eta).T).T                                  # q(a_i|s) over the N samples
    dual = eta * cfg.epsilon + eta * np.mean(np.log(np.mean(np.exp(q / eta), axis=0)))   # g(eta)
    raw = plain_net(learner.policy, obs)
    mean, std = raw[:, :A], np.logaddexp(0.0, raw[:, A:]) * learner._gauss_scale + cfg.min_scale
    fit_mean = -np.sum(weights[..., None] * gaussian_log_density(samples, mean, target_std)) / len(obs)
    fit_std = -np.sum(weights[..., None] * gaussian_log_density(samples, target_mean, std)) / len(obs)
    kl_mean = np.mean((mean - target_mean) ** 2 / (2 * target_std ** 2), axis=0)             # per dimension
    kl_std = np.mean(np.log(std / target_std) + target_std ** 2 / (2 * std ** 2) - 0.5, axis=0)
    policy_loss = fit_mean + fit_std + np.sum(alpha_mean * kl_mean) + np.sum(alpha_std * kl_std)
    alpha_loss = (np.sum(alpha_mean * (cfg.epsilon_mean - kl_mean))
                  + np.sum(alpha_std * (cfg.epsilon_std - kl_std)))
    return {"policy_loss": policy_loss, "temperature_loss": dual, "alpha_loss": alpha_loss,
            "kl_mean_rel": np.mean(kl_mean) / cfg.epsilon_mean,
            "kl_std_rel": np.mean(kl_std) / cfg.epsilon_std}


def plain_discrete(learner, obs, action, reward, discount, next_obs):
    """Discrete MPO over joint actions of a product of categorical heads: the critic's target (Z(s', a')
    mixed by pi_target over every joint a'), its loss on the taken action, the exact E-step over every
    joint action, each head fitted to its marginal of q within its KL bound."""
    cfg, heads = learner.config, learner.heads
    B, J, K = len(obs), learner.num_joint, cfg.num_atoms
    split = np.cumsum(heads)[:-1]
    pi_heads = lambda logits: [plain_softmax(part) for part in np.split(logits, split, axis=1)]
    target_heads = pi_heads(plain_net(learner.policy_target, next_obs))
    joint_prior = target_heads[0]
    for p in target_heads[1:]:                                                  # pi(a) = prod_h pi_h(a_h)
        joint_prior = (joint_prior[:, :, None] * p[:, None, :]).reshape(B, -1)
    z = plain_softmax(plain_net(learner.critic_target, next_obs).reshape(B, J, K))   # Z(s', a') per a'
    q = z @ learner.atoms                                                            # (B, J)
    target = plain_projection(learner.atoms, np.einsum("bj,bjk->bk", joint_prior, z), reward, discount)
    taken = np.ravel_multi_index(tuple(action.T), heads)
    logits = plain_net(learner.critic, obs).reshape(B, J, K)[np.arange(B), taken]
    critic_loss = plain_cross_entropy(logits, target)
    eta = np.logaddexp(0.0, learner.duals["temperature_param"][0]) + agents.DUAL_EPSILON
    alpha = np.logaddexp(0.0, learner.duals["alpha_param"]) + agents.DUAL_EPSILON
    posterior = joint_prior * np.exp(q / eta)
    posterior /= posterior.sum(axis=1, keepdims=True)                         # q(a|s) ∝ pi(a|s) exp(Q/eta)
    dual = eta * cfg.epsilon + eta * np.mean(np.log(np.sum(joint_prior * np.exp(q / eta), axis=1)))
    online_heads = pi_heads(plain_net(learner.policy, next_obs))
    joint = posterior.reshape((B,) + tuple(heads))
    policy_loss, kls = 0.0, []
    for h, (pi, pi_target) in enumerate(zip(online_heads, target_heads)):
        marginal = joint.sum(axis=tuple(1 + j for j in range(len(heads)) if j != h))
        kls.append(np.mean(np.sum(pi_target * np.log(pi_target / pi), axis=1)))       # KL(pi_target || pi)
        policy_loss += -np.mean(np.sum(marginal * np.log(pi), axis=1)) + alpha[h] * kls[-1]
    alpha_loss = np.sum(alpha * (cfg.epsilon_policy - np.array(kls)))
    return {"critic_loss": critic_loss, "policy_loss": policy_loss, "temperature_loss": dual,
            "alpha_loss": alpha_loss, "kl_rel": np.mean(kls) / cfg.epsilon_policy}


# ---------------------------------------------------------------------------
# The fast forms against the plain ones
# ---------------------------------------------------------------------------
SMALL = dict(critic_hidden=(16, 16), policy_hidden=(16, 16), num_samples=5, dtype="float64", replay_size=1000)


def _batch(rng, B, O, action):
    return (rng.normal(size=(B, O)), action, rng.normal(size=B), np.where(rng.random(B) < 0.2, 0.0, 0.99),
            rng.normal(size=(B, O)))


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


def test_dmpo_losses_are_the_plain_critic_and_mpo_losses(recorded_noise):
    rng = np.random.default_rng(0)
    learner = agents.make_learner("dmpo", 6, 2, seed=3, **SMALL)
    learner.duals["temperature_param"][:] = 0.3                        # away from the initial values
    learner.duals["alpha_mean_param"][:] = [1.0, -2.0]
    obs, action, reward, discount, next_obs = _batch(rng, 12, 6, rng.uniform(-1, 1, (12, 2)))
    stats = learner._losses_continuous(obs, action, reward, discount, next_obs)[0]
    target, q, samples, mean, std = plain_critic_target(learner, reward, discount, next_obs,
                                                        recorded_noise[0])
    critic_loss = plain_cross_entropy(plain_net(learner.critic, np.concatenate([obs, action], axis=1)),
                                      target)
    assert stats["critic_loss"] == pytest.approx(critic_loss, rel=1e-9)
    assert stats["q_mean"] == pytest.approx(np.mean(q), rel=1e-9)
    plain = plain_gaussian_mpo(learner, next_obs, samples, q, mean, std)      # the policy loss at s'
    for name, value in plain.items():
        assert stats[name] == pytest.approx(value, rel=1e-8, abs=1e-12), name


def test_d4pg_and_ddpg_critics_are_the_plain_ones(recorded_noise):
    rng = np.random.default_rng(1)
    for preset in ("d4pg", "ddpg"):
        learner = agents.make_learner(preset, 5, 2, seed=2, **SMALL)
        obs, action, reward, discount, next_obs = _batch(rng, 10, 5, rng.uniform(-1, 1, (10, 2)))
        stats = learner._losses_continuous(obs, action, reward, discount, next_obs)[0]
        next_action = np.tanh(plain_net(learner.policy_target, next_obs))          # mu'(s'), no noise
        out = plain_net(learner.critic_target, np.concatenate([next_obs, next_action], axis=1))
        online = plain_net(learner.critic, np.concatenate([obs, action], axis=1))
        if preset == "ddpg":                       # y = r + d Q'(s', mu'(s')), L = mean 0.5 (Q - y)^2
            expected = np.mean(0.5 * (online[:, 0] - (reward + discount * out[:, 0])) ** 2)
        else:
            expected = plain_cross_entropy(online, plain_projection(learner.atoms, plain_softmax(out), reward,
                                                                    discount))
        assert stats["critic_loss"] == pytest.approx(expected, rel=1e-9), preset


def test_the_hlas_discrete_mpo_is_the_plain_one():
    rng = np.random.default_rng(2)
    learner = agents.make_learner("dmpo_discrete", 7, (4, 6), seed=5, **SMALL)
    learner.duals["temperature_param"][:] = -0.5
    learner.duals["alpha_param"][:] = [0.5, 2.0]
    action = np.stack([rng.integers(0, 4, 16), rng.integers(0, 6, 16)], axis=1)
    batch = _batch(rng, 16, 7, action)
    stats = learner._losses_discrete(*batch)[0]
    for name, value in plain_discrete(learner, *batch).items():
        assert stats[name] == pytest.approx(value, rel=1e-8, abs=1e-12), name


def test_the_plain_projection_is_c51s():
    atoms = np.linspace(-2.0, 2.0, 5)
    probs = np.array([[0.0, 0.5, 0.5, 0.0, 0.0]])
    # every atom moves by half a step
    projected = plain_projection(atoms, probs, np.array([0.5]), np.array([1.0]))
    np.testing.assert_allclose(projected, [[0.0, 0.25, 0.5, 0.25, 0.0]])
    np.testing.assert_allclose(projected,
                               agents.categorical_projection(atoms, probs, np.array([0.5]), np.array([1.0])))
