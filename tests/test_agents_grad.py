"""Finite-difference gradient checks in float64 for every layer and every loss of agents.py.

Centred differences; the relative error ||analytic - numeric|| / (||analytic|| + ||numeric||) must be
below 1e-6.
"""
import numpy as np
import pytest

import agents

TOL = 1e-6
EPS = 1e-6


def numeric_grad(f, x, eps=EPS):
    """d f / d x by centred differences, perturbing x in place."""
    grad = np.zeros_like(x, dtype=float)
    flat, gflat = x.reshape(-1), grad.reshape(-1)
    for i in range(flat.size):
        old = flat[i]
        flat[i] = old + eps
        up = f()
        flat[i] = old - eps
        down = f()
        flat[i] = old
        gflat[i] = (up - down) / (2 * eps)
    return grad


def rel_error(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.linalg.norm(a - b) / max(np.linalg.norm(a) + np.linalg.norm(b), 1e-30)


def check(analytic, f, x):
    numeric = numeric_grad(f, x)
    assert np.linalg.norm(numeric) > 0, "the check would pass trivially"
    assert rel_error(analytic, numeric) < TOL, rel_error(analytic, numeric)


RNG = np.random.default_rng(0)


# ---------------------------------------------------------------------------
# Layers and the MLP
# ---------------------------------------------------------------------------
def test_linear_gradients_2d_and_3d():
    for shape in ((5, 4), (3, 5, 4)):
        x, W, b = RNG.normal(size=shape), RNG.normal(size=(4, 3)), RNG.normal(size=3)
        upstream = RNG.normal(size=shape[:-1] + (3,))
        loss = lambda x=x, W=W, b=b, upstream=upstream: float(
            np.sum(agents.linear_forward(x, W, b)[0] * upstream))
        dx, dW, db = agents.linear_backward(upstream, agents.linear_forward(x, W, b)[1], W)
        check(dx, loss, x)
        check(dW, loss, W)
        check(db, loss, b)


def test_layernorm_gradients():
    x, g, b = RNG.normal(size=(6, 5)), RNG.normal(size=5), RNG.normal(size=5)
    upstream = RNG.normal(size=(6, 5))
    loss = lambda: float(np.sum(agents.layernorm_forward(x, g, b)[0] * upstream))
    dx, dg, db = agents.layernorm_backward(upstream, agents.layernorm_forward(x, g, b)[1], g)
    check(dx, loss, x)
    check(dg, loss, g)
    check(db, loss, b)


@pytest.mark.parametrize("name", ["tanh", "elu", "relu"])
def test_activation_gradients(name):
    forward, backward = agents.ACTIVATIONS[name]
    x = RNG.normal(size=(7, 4))
    x[np.abs(x) < 1e-3] = 0.5                     # keep away from relu's kink
    upstream = RNG.normal(size=x.shape)
    loss = lambda: float(np.sum(forward(x)[0] * upstream))
    check(backward(upstream, forward(x)[1]), loss, x)


@pytest.mark.parametrize("layer_norm", [True, False])
def test_mlp_gradients_for_every_parameter_and_the_input(layer_norm):
    net = agents.MLP((4, 6, 5, 3), np.random.default_rng(1), layer_norm=layer_norm, dtype=np.float64)
    x, upstream = RNG.normal(size=(8, 4)), RNG.normal(size=(8, 3))
    loss = lambda: float(np.sum(net(x) * upstream))
    dx, grads = net.backward(upstream, net.forward(x)[1])
    check(dx, loss, x)
    assert set(grads) == set(net.params)
    for key, value in net.params.items():
        check(grads[key], loss, value)


# ---------------------------------------------------------------------------
# Critic losses
# ---------------------------------------------------------------------------
def test_td_loss_gradient():
    q, target = RNG.normal(size=9), RNG.normal(size=9)
    check(agents.td_loss(q, target)[1], lambda: agents.td_loss(q, target)[0], q)


def test_categorical_cross_entropy_gradient_toward_a_projected_target():
    atoms = np.linspace(-10, 10, 11)
    probs = agents.softmax(RNG.normal(size=(6, 11)))
    target = agents.categorical_projection(atoms, probs, RNG.normal(size=6) * 3, np.full(6, 0.9))
    logits = RNG.normal(size=(6, 11))
    loss = lambda: agents.categorical_cross_entropy(logits, target)[0]
    check(agents.categorical_cross_entropy(logits, target)[1], loss, logits)


def _learner(kind, action_dim=2, **kw):
    kw = dict(dict(critic_hidden=(8, 8), policy_hidden=(8, 8), num_atoms=11, v_min=-5.0, v_max=5.0,
                   num_samples=4, dtype="float64"), **kw)
    return agents.make_learner(kind, 3, action_dim, seed=2, **kw)


@pytest.mark.parametrize("kind", ["ddpg", "d4pg"])
def test_critic_loss_gradients_through_the_network(kind):
    learner = _learner(kind)
    obs, action = RNG.normal(size=(5, 3)), np.tanh(RNG.normal(size=(5, 2)))
    if kind == "ddpg":
        target = RNG.normal(size=5)
    else:
        target = agents.categorical_projection(learner.atoms, agents.softmax(RNG.normal(size=(5, 11))),
                                               RNG.normal(size=5), np.full(5, 0.9))
    grads = learner.critic_loss(obs, action, target)[1]
    for key, value in learner.critic.params.items():
        check(grads[key], lambda: learner.critic_loss(obs, action, target)[0], value)


def test_discrete_critic_loss_gradients():
    learner = _learner("dmpo_discrete", action_dim=(2, 3))
    obs, action = RNG.normal(size=(5, 3)), np.stack([RNG.integers(0, 2, 5), RNG.integers(0, 3, 5)], axis=1)
    target = agents.softmax(RNG.normal(size=(5, 11)))
    grads = learner.discrete_critic_loss(obs, action, target)[1]
    for key, value in learner.critic.params.items():
        check(grads[key], lambda: learner.discrete_critic_loss(obs, action, target)[0], value)


# ---------------------------------------------------------------------------
# Policy losses
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["ddpg", "d4pg"])
def test_dpg_gradients_through_the_critic(kind):
    learner = _learner(kind)
    for value in learner.critic.params.values():       # a critic that is not flat in the action
        value += RNG.normal(size=value.shape) * 0.5
    obs = RNG.normal(size=(6, 3))
    grads = learner.dpg_loss(obs)[1]
    for key, value in learner.policy.params.items():
        check(grads[key], lambda: learner.dpg_loss(obs)[0], value)


def _gaussian_case():
    N, B, A = 5, 4, 3
    mean, target_mean = RNG.normal(size=(B, A)), RNG.normal(size=(B, A))
    std, target_std = np.exp(RNG.normal(size=(B, A)) * 0.3), np.exp(RNG.normal(size=(B, A)) * 0.3)
    actions = target_mean + target_std * RNG.normal(size=(N, B, A))
    weights = agents.softmax(RNG.normal(size=(N, B)), axis=0)
    alpha_mean, alpha_std = np.exp(RNG.normal(size=A)), np.exp(RNG.normal(size=A))
    return actions, weights, mean, std, target_mean, target_std, alpha_mean, alpha_std


def test_gaussian_mpo_m_step_with_both_kl_terms():
    actions, weights, mean, std, target_mean, target_std, alpha_mean, alpha_std = _gaussian_case()
    loss = lambda: agents.gaussian_mpo_loss(actions, weights, mean, std, target_mean, target_std,
                                            alpha_mean, alpha_std)[0]
    _, d_mean, d_std, _, _ = agents.gaussian_mpo_loss(actions, weights, mean, std, target_mean, target_std,
                                                      alpha_mean, alpha_std)
    check(d_mean, loss, mean)
    check(d_std, loss, std)


def test_gaussian_kl_terms_match_their_closed_form():
    actions, weights, mean, std, target_mean, target_std, _, _ = _gaussian_case()
    _, _, _, kl_mean, kl_std = agents.gaussian_mpo_loss(actions, weights, mean, std, target_mean, target_std,
                                                        np.zeros(3), np.zeros(3))
    # KL(N(m1, s1) || N(m2, s2)) = log(s2/s1) + (s1^2 + (m1 - m2)^2) / (2 s2^2) - 1/2
    kl = lambda m1, s1, m2, s2: np.log(s2 / s1) + (s1**2 + (m1 - m2) ** 2) / (2 * s2**2) - 0.5
    np.testing.assert_allclose(kl_mean, kl(target_mean, target_std, mean, target_std).mean(axis=0),
                               rtol=1e-12)
    np.testing.assert_allclose(kl_std, kl(target_mean, target_std, target_mean, std).mean(axis=0), rtol=1e-12)


def test_mpo_eta_dual_gradient():
    q = RNG.normal(size=(6, 5)) * 3
    eta = np.array([1.7])
    loss = lambda: agents.mpo_e_step(q, eta[0], 0.1)[1]
    check(np.array([agents.mpo_e_step(q, eta[0], 0.1)[2]]), loss, eta)


def test_kl_dual_gradient():
    alpha, kl = np.exp(RNG.normal(size=4)), np.abs(RNG.normal(size=4))
    check(agents.kl_dual(alpha, 0.01, kl)[1], lambda: agents.kl_dual(alpha, 0.01, kl)[0], alpha)


def test_learner_mpo_gradients_through_the_gaussian_head_and_the_duals():
    learner = _learner("dmpo", action_dim=3)
    obs = RNG.normal(size=(4, 3))
    target_mean, target_std = learner.gaussian_head(learner.policy(obs) + RNG.normal(size=(4, 6)) * 0.3)
    actions = target_mean + target_std * RNG.normal(size=(5, 4, 3))
    q = RNG.normal(size=(5, 4)) * 2
    learner.duals["eta_param"][:] = 0.3        # moderate values, so every dual matters
    learner.duals["alpha_mean_param"][:] = [0.1, -0.2, 0.4]
    learner.duals["alpha_std_param"][:] = [0.5, 0.0, -0.3]
    run = lambda: learner.mpo_loss(obs, actions, q, target_mean, target_std)
    stats, policy_grads, dual_grads = run()
    for key, value in learner.policy.params.items():
        check(policy_grads[key], lambda: run()[0]["policy_loss"], value)
    check(dual_grads["eta_param"], lambda: run()[0]["eta_loss"],
          learner.duals["eta_param"])
    check(dual_grads["alpha_mean_param"], lambda: run()[0]["alpha_loss"], learner.duals["alpha_mean_param"])
    check(dual_grads["alpha_std_param"], lambda: run()[0]["alpha_loss"], learner.duals["alpha_std_param"])


@pytest.mark.parametrize("heads", [(4,), (2, 3)])
def test_categorical_mpo_gradients(heads):
    B, J = 5, int(np.prod(heads))
    logits, target_logits = RNG.normal(size=(B, sum(heads))), RNG.normal(size=(B, sum(heads)))
    learner = _learner("dmpo_discrete", action_dim=heads)
    log_prior = learner.joint_log_prior(target_logits)
    q = RNG.normal(size=(B, J)) * 2
    eta, alpha = np.array([1.3]), np.exp(RNG.normal(size=len(heads)))
    run = lambda: agents.categorical_mpo_loss(log_prior, q, logits, target_logits, heads, eta[0], 0.1,
                                              alpha, 0.01)
    loss, dual, d_dual, d_logits, _ = run()
    check(d_logits, lambda: run()[0], logits)
    check(np.array([d_dual]), lambda: run()[1], eta)


def test_learner_discrete_mpo_gradients_and_duals():
    heads = (2, 3)
    learner = _learner("dmpo_discrete", action_dim=heads)
    obs = RNG.normal(size=(4, 3))
    target_logits = learner.policy(obs) + RNG.normal(size=(4, 5))
    log_prior, q = learner.joint_log_prior(target_logits), RNG.normal(size=(4, 6)) * 2
    learner.duals["eta_param"][:] = 0.2
    learner.duals["alpha_param"][:] = [0.3, -0.4]
    run = lambda: learner.discrete_mpo_loss(obs, log_prior, q, target_logits)
    _, policy_grads, dual_grads = run()
    for key, value in learner.policy.params.items():
        check(policy_grads[key], lambda: run()[0]["policy_loss"], value)
    check(dual_grads["eta_param"], lambda: run()[0]["eta_loss"],
          learner.duals["eta_param"])
    check(dual_grads["alpha_param"], lambda: run()[0]["alpha_loss"], learner.duals["alpha_param"])


def test_joint_log_prior_is_the_product_of_heads():
    learner = _learner("dmpo_discrete", action_dim=(2, 3))
    logits = RNG.normal(size=(3, 5))
    joint = learner.joint_log_prior(logits)
    first, second = agents.log_softmax(logits[:, :2]), agents.log_softmax(logits[:, 2:])
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(joint[:, i * 3 + j], first[:, i] + second[:, j], rtol=1e-12)
    np.testing.assert_allclose(np.exp(joint).sum(axis=1), 1.0, rtol=1e-12)


def test_one_eta_dual_for_sampled_and_exact_e_steps():
    """N samples of pi_target (prior 1/N each) are the exact E-step with a uniform prior over N actions."""
    q, eta = RNG.normal(size=(6, 5)) * 3, 1.7
    sampled = agents.mpo_e_step(q, eta, 0.1)
    exact = agents.mpo_e_step(q.T, eta, 0.1, log_prior=np.full((5, 6), -np.log(6)), axis=1)
    np.testing.assert_allclose(exact[0], sampled[0].T, rtol=1e-12)
    np.testing.assert_allclose(exact[1:], sampled[1:], rtol=1e-12)
    log_prior = agents.log_softmax(RNG.normal(size=(5, 6)))
    eta_array = np.array([eta])
    run = lambda: agents.mpo_e_step(q.T, eta_array[0], 0.1, log_prior, axis=1)
    check(np.array([run()[2]]), lambda: run()[1], eta_array)


@pytest.mark.parametrize("layer_norm", [True, False])
def test_infer_and_the_tiled_critic_give_forwards_numbers(layer_norm):
    """The cache-free paths (target networks, acting) compute what forward computes."""
    net = agents.MLP((5, 7, 6, 4), np.random.default_rng(3), layer_norm=layer_norm, dtype=np.float64)
    x = RNG.normal(size=(9, 5)) * 2
    np.testing.assert_allclose(net.infer(x.copy()), net.forward(x)[0], rtol=1e-12, atol=1e-12)
    learner = _learner("d4pg", action_dim=2)
    obs, actions = RNG.normal(size=(4, 3)), np.tanh(RNG.normal(size=(5, 4, 2)))
    tiled = learner._critic_tiled(learner.critic, obs, actions)
    direct = learner.critic.forward(np.concatenate([np.broadcast_to(obs, (5, 4, 3)), actions], axis=2))[0]
    np.testing.assert_allclose(tiled, direct, rtol=1e-12, atol=1e-12)


def test_softmax_last_is_softmax_even_where_exp_would_overflow():
    logits = RNG.normal(size=(6, 11)) * 3
    logits[2, 4] = 500.0                                   # > 88 above its row's mean: the fallback path
    np.testing.assert_allclose(agents.softmax_last(logits), agents.softmax(logits), rtol=1e-12)
    small = logits.astype(np.float32)
    np.testing.assert_allclose(agents.softmax_last(small), agents.softmax(small), rtol=1e-5, atol=1e-7)
