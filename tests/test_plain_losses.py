"""An oracle that shares no code with the learner: every preset's losses, their gradients and one update,
written plainly from the learner's weights (docs/TUTORIAL.md, Step 5).

agents.Learner computes an update with forms chosen for speed (the target critic on N sampled actions
without caches and with its layer norm folded into the first layer, softmaxes as matrix-vector sums,
the discrete critic's head applied to the taken action only) and differentiates them by hand. Nothing of
agents.py's networks, heads, losses or optimizer is used here: the oracle reads the learner's weight
arrays and its config's numbers, and

- runs every network as the textbook LayerNormMLP (Linear -> LayerNorm -> tanh, then Linear -> ELU, then
  a Linear head), one matrix product at a time, with its own constants;
- writes the heads (tanh for DPG, the softplus-scaled diagonal Gaussian for MPO, a product of softmaxes
  for the HLA) and every loss (TD; C51's projection by its hat-function formula and the cross-entropy;
  DPG; MPO's E-step weights, M-steps, eta and KL duals, Abdolmaleki et al., 2018) one line per
  equation;
- differentiates them by centred finite differences in float64 (test_agents_grad.numeric_grad, step 1e-6);
- steps its own copy of the weights as the learner's update() should: the target networks copied from the
  online ones every ``target_period`` learner steps, each network's gradient clipped by its global norm,
  Adam with its bias correction (Kingma & Ba, 2015), the duals floored.

The learner and the oracle get the same batch and the same normal draws (recorded as the learner draws
them: inputs to the losses, like the batch). The tests compare every loss the learner reports and every
gradient it computes analytically (``Learner._losses_continuous`` / ``_losses_discrete``, the functions
update() calls), and its parameters after two update() calls. A preset is one entry of CASES: its
targets, its critic's and its policy's plain losses, and which loss trains which parameters.
"""
import copy
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from test_agents_grad import numeric_grad, rel_error  # centred differences (step 1e-6), relative error

import agents

# The oracle's own constants, each from where the learner says its value comes from
LN_EPS = 1e-5                       # LayerNorm's variance floor (Sonnet's default)
ADAM_B1, ADAM_B2, ADAM_EPS = 0.9, 0.999, 1e-8   # Adam's defaults (Kingma & Ba, 2015; Sonnet)
DUAL_EPSILON = 1e-8                 # ACME MPO: a dual is softplus(parameter) + 1e-8
DUAL_FLOOR = -18.0                  # ACME MPO: the duals' parameters are floored here after a step
GRAD_TOL = 1e-6                     # relative error of a gradient, ||a - n|| / (||a|| + ||n||)
NETWORKS = ("critic", "policy", "critic_target", "policy_target")


# ---------------------------------------------------------------------------
# The plain network and heads
# ---------------------------------------------------------------------------
def plain_mlp(w, x):
    """ACME's LayerNormMLP from its weights ``w`` (W0, b0, ln_g, ln_b, W1, b1, ..., the head last):
    h = tanh(LayerNorm(x W0 + b0)), h = ELU(h W_i + b_i) for each later hidden layer, out = h W_L + b_L.
    x (B, I) -> (B, out)."""
    last = sum(key.startswith("W") for key in w) - 1
    h = x @ w["W0"] + w["b0"]
    centred = h - h.mean(axis=-1, keepdims=True)
    h = np.tanh(centred / np.sqrt(np.mean(centred ** 2, axis=-1, keepdims=True) + LN_EPS) * w["ln_g"]
                + w["ln_b"])
    for i in range(1, last):
        z = h @ w[f"W{i}"] + w[f"b{i}"]
        h = np.where(z > 0, z, np.expm1(np.minimum(z, 0.0)))           # ELU (Clevert et al., 2016)
    return h @ w[f"W{last}"] + w[f"b{last}"]


def plain_softplus(x):
    return np.log1p(np.exp(-np.abs(x))) + np.maximum(x, 0.0)             # log(1 + e^x), without overflow


def plain_softmax(logits):
    e = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def plain_dual(parameter):
    """An MPO dual (eta or a KL multiplier) from its unconstrained parameter."""
    return plain_softplus(parameter) + DUAL_EPSILON


def plain_gaussian(raw, cfg):
    """The MPO policy's head: mean raw[:, :A], std = softplus(raw[:, A:]) init_scale / softplus(0) +
    min_scale (so std = init_scale at raw 0)."""
    A = raw.shape[-1] // 2
    return raw[:, :A], plain_softplus(raw[:, A:]) * cfg.init_scale / math.log(2.0) + cfg.min_scale


def plain_atoms(cfg):
    return np.linspace(cfg.v_min, cfg.v_max, cfg.num_atoms)


def plain_projection(atoms, probs, rewards, discounts):
    """C51: each atom z_j moved to clip(r + d z_j) gives atom z_i the share max(0, 1 - |z'_j - z_i| / dz)."""
    dz = atoms[1] - atoms[0]
    moved = np.clip(rewards[:, None] + discounts[:, None] * atoms[None, :], atoms[0], atoms[-1])    # (B, K)
    share = np.maximum(0.0, 1.0 - np.abs(moved[:, :, None] - atoms[None, None, :]) / dz)           # (B, K, K)
    return np.einsum("bj,bji->bi", probs, share)


def plain_cross_entropy(logits, target):
    """-mean_b sum_k target_k log softmax(logits)_k."""
    return -np.mean(np.sum(target * np.log(plain_softmax(logits)), axis=1))


def gaussian_log_density(a, mean, std):
    return -0.5 * ((a - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)


# ---------------------------------------------------------------------------
# The plain losses. w holds the weights of NETWORKS and "duals". Each preset's form is its targets, which
# read only the target networks (so a gradient step holds them fixed), then its critic's and its policy's
# losses, each returning the values of the learner's stats.
# ---------------------------------------------------------------------------
def policy_rows(cfg, discount):
    """The rows the policy and dual losses use: all, or (policy_on_terminal False) those with discount > 0."""
    return np.ones(len(discount), bool) if cfg.policy_on_terminal else discount > 0


def critic_out(w_critic, states, actions):
    """A continuous critic's output at (s, a): (B, K) atom logits, or (B, 1) for a scalar critic."""
    return plain_mlp(w_critic, np.concatenate([states, actions], axis=1))


def expected_value(cfg, out):
    """Q = the scalar critic's output, or sum_k softmax(out)_k z_k of a categorical one: (B, K) -> (B,)."""
    return plain_softmax(out) @ plain_atoms(cfg) if cfg.critic == "categorical" else out[:, 0]


def continuous_targets(w, cfg, batch, noise):
    """DDPG, D4PG and DMPO: a' from the target policy at s' (mu'(s') for DPG, N samples of its Gaussian
    for MPO), their values under the target critic, and the critic's target r + d Z(s', a')."""
    _, _, reward, discount, next_obs = batch
    t = {}
    target_raw = plain_mlp(w["policy_target"], next_obs)
    if cfg.policy == "dpg":
        t["actions"] = np.tanh(target_raw)[None]                                      # (1, B, A)
    else:
        t["mean"], t["std"] = plain_gaussian(target_raw, cfg)
        t["actions"] = t["mean"] + t["std"] * noise                                   # (N, B, A)
    next_out = [critic_out(w["critic_target"], next_obs, np.clip(a, -1.0, 1.0)) for a in t["actions"]]
    t["q"] = np.stack([expected_value(cfg, out) for out in next_out])                 # (N, B)
    if cfg.critic == "categorical":       # Z(s') the mean of the samples' distributions, on the atoms
        t["y"] = plain_projection(plain_atoms(cfg), np.mean([plain_softmax(o) for o in next_out], axis=0),
                                  reward, discount)
    else:                                 # y = r + d mean_i Q'(s', a'_i)
        t["y"] = reward + discount * t["q"].mean(axis=0)
    return t


def continuous_critic(w, cfg, batch, t):
    """The critic's loss at (s, a) toward t["y"]."""
    obs, action = batch[:2]
    online = critic_out(w["critic"], obs, action)
    if cfg.critic == "categorical":
        critic_loss = plain_cross_entropy(online, t["y"])
    else:                                                 # L = mean 0.5 (Q(s, a) - y)^2
        critic_loss = np.mean(0.5 * (online[:, 0] - t["y"]) ** 2)
    return {"critic_loss": critic_loss, "q_mean": np.mean(t["q"])}


def continuous_policy(w, cfg, batch, t):
    """The policy's losses at s' (as ACME): DPG's, or MPO's with its duals'."""
    discount, next_obs = batch[3:]
    stats, keep = {}, policy_rows(cfg, discount)
    states = next_obs[keep]
    if cfg.policy == "dpg":                               # L = -mean_b Q(s', tanh(mu(s')))
        pi = np.tanh(plain_mlp(w["policy"], states))
        stats["policy_loss"] = -np.mean(expected_value(cfg, critic_out(w["critic"], states, pi)))
        return stats
    return plain_gaussian_mpo(w, cfg, states, t["actions"][:, keep], t["q"][:, keep], t["mean"][keep],
                              t["std"][keep])


def plain_gaussian_mpo(w, cfg, states, samples, q, target_mean, target_std):
    """MPO for a diagonal Gaussian (Abdolmaleki et al., 2018): E-step weights, eta's dual g(eta),
    the decoupled M-step with its KL terms, the multipliers' losses."""
    d = w["duals"]
    eta = plain_dual(d["eta_param"][0])
    alpha_mean, alpha_std = plain_dual(d["alpha_mean_param"]), plain_dual(d["alpha_std_param"])
    weights = np.exp(q / eta) / np.sum(np.exp(q / eta), axis=0)              # q(a_i|s) over the N samples
    dual = eta * cfg.epsilon + eta * np.mean(np.log(np.mean(np.exp(q / eta), axis=0)))   # g(eta)
    mean, std = plain_gaussian(plain_mlp(w["policy"], states), cfg)
    fit_mean = -np.sum(weights[..., None] * gaussian_log_density(samples, mean, target_std)) / len(states)
    fit_std = -np.sum(weights[..., None] * gaussian_log_density(samples, target_mean, std)) / len(states)
    kl_mean = np.mean((mean - target_mean) ** 2 / (2 * target_std ** 2), axis=0)          # per dimension
    kl_std = np.mean(np.log(std / target_std) + target_std ** 2 / (2 * std ** 2) - 0.5, axis=0)
    return {"policy_loss": fit_mean + fit_std + np.sum(alpha_mean * kl_mean) + np.sum(alpha_std * kl_std),
            "eta_loss": dual,
            "alpha_loss": (np.sum(alpha_mean * (cfg.epsilon_mean - kl_mean))
                           + np.sum(alpha_std * (cfg.epsilon_std - kl_std))),
            "eta": eta, "alpha_mean": np.mean(alpha_mean), "alpha_std": np.mean(alpha_std),
            "kl_mean_rel": np.mean(kl_mean) / cfg.epsilon_mean,
            "kl_std_rel": np.mean(kl_std) / cfg.epsilon_std, "std_mean": np.mean(std)}


def categorical_heads(cfg, logits):
    """A product of categorical heads' probabilities from the policy's logits: [(B, heads[h]) per head]."""
    return [plain_softmax(part) for part in np.split(logits, np.cumsum(cfg.heads)[:-1], axis=1)]


def discrete_targets(w, cfg, batch, noise):
    """Discrete MPO (the HLA): pi_target(a'|s') of every joint action a' (the product of its heads), Z(s', a')
    and Q(s', a') of every joint action, and the critic's target: Z(s', .) mixed by pi_target, projected."""
    _, _, reward, discount, next_obs = batch
    B, J = len(next_obs), math.prod(cfg.heads)
    t = {"heads": categorical_heads(cfg, plain_mlp(w["policy_target"], next_obs))}
    prior = t["heads"][0]
    for p in t["heads"][1:]:                                                 # pi(a) = prod_h pi_h(a_h)
        prior = (prior[:, :, None] * p[:, None, :]).reshape(B, -1)
    z = plain_softmax(plain_mlp(w["critic_target"], next_obs).reshape(B, J, cfg.num_atoms))
    t["prior"], t["q"] = prior, z @ plain_atoms(cfg)                                   # (B, J), (B, J)
    t["y"] = plain_projection(plain_atoms(cfg), np.einsum("bj,bjk->bk", prior, z), reward, discount)
    return t


def discrete_critic(w, cfg, batch, t):
    """The critic's cross-entropy on the taken joint action's distribution."""
    obs, action, B = batch[0], batch[1], len(batch[0])
    taken = np.ravel_multi_index(tuple(action.T), cfg.heads)
    logits = plain_mlp(w["critic"], obs).reshape(B, math.prod(cfg.heads), cfg.num_atoms)[np.arange(B), taken]
    return {"critic_loss": plain_cross_entropy(logits, t["y"]), "q_mean": np.mean(t["q"])}


def discrete_policy(w, cfg, batch, t):
    """The exact E-step over every joint action, each head fitted to its marginal of q within its KL
    bound, and the duals' losses."""
    discount, next_obs, heads = batch[3], batch[4], cfg.heads
    keep = policy_rows(cfg, discount)
    prior, q = t["prior"][keep], t["q"][keep]
    eta = plain_dual(w["duals"]["eta_param"][0])
    alpha = plain_dual(w["duals"]["alpha_param"])
    posterior = prior * np.exp(q / eta) / np.sum(prior * np.exp(q / eta), axis=1, keepdims=True)   # q(a|s)
    dual = eta * cfg.epsilon + eta * np.mean(np.log(np.sum(prior * np.exp(q / eta), axis=1)))      # g(eta)
    posterior = posterior.reshape((len(q),) + tuple(heads))
    online_heads = categorical_heads(cfg, plain_mlp(w["policy"], next_obs[keep]))
    policy_loss, kls = 0.0, []
    for h, (pi, pi_target) in enumerate(zip(online_heads, t["heads"])):
        pi_target = pi_target[keep]
        marginal = posterior.sum(axis=tuple(1 + j for j in range(len(heads)) if j != h))       # q_h
        kls.append(np.mean(np.sum(pi_target * np.log(pi_target / pi), axis=1)))    # KL(pi_target || pi)
        policy_loss += -np.mean(np.sum(marginal * np.log(pi), axis=1)) + alpha[h] * kls[-1]
    return {"policy_loss": policy_loss, "eta_loss": dual,
            "alpha_loss": np.sum(alpha * (cfg.epsilon_policy - np.array(kls))), "eta": eta,
            "alpha": np.mean(alpha), "kl_rel": np.mean(kls) / cfg.epsilon_policy}


# ---------------------------------------------------------------------------
# The presets: one entry each
# ---------------------------------------------------------------------------
@dataclass
class Case:
    """One preset (and overrides) as the oracle sees it.

    targets: (w, cfg, batch, noise) -> the quantities read off the target networks (held in a step).
    losses: functions (w, cfg, batch, targets) -> {stat name: value}, the plain losses (critic, policy).
    trains: the parameters each loss trains: "critic", "policy", or a key of the learner's duals ->
        the loss's name among the stats.
    action_dim, overrides: what make_learner is given.
    """

    preset: str
    targets: object
    losses: tuple
    trains: dict
    action_dim: int | tuple[int, ...] = 2
    overrides: dict = field(default_factory=dict)

    def plain(self, w, cfg, batch, noise):
        """Every stat of the plain losses."""
        targets = self.targets(w, cfg, batch, noise)
        return {k: v for losses in self.losses for k, v in losses(w, cfg, batch, targets).items()}


DPG_TRAINS = {"critic": "critic_loss", "policy": "policy_loss"}
GAUSSIAN_MPO_TRAINS = dict(DPG_TRAINS, eta_param="eta_loss",
                           alpha_mean_param="alpha_loss", alpha_std_param="alpha_loss")
DISCRETE_MPO_TRAINS = dict(DPG_TRAINS, eta_param="eta_loss", alpha_param="alpha_loss")
CONTINUOUS = (continuous_targets, (continuous_critic, continuous_policy))
DISCRETE = (discrete_targets, (discrete_critic, discrete_policy))
CASES = {
    "ddpg": Case("ddpg", *CONTINUOUS, DPG_TRAINS),
    "d4pg": Case("d4pg", *CONTINUOUS, DPG_TRAINS),
    "dmpo": Case("dmpo", *CONTINUOUS, GAUSSIAN_MPO_TRAINS),
    "dmpo_discrete": Case("dmpo_discrete", *DISCRETE, DISCRETE_MPO_TRAINS, action_dim=(3, 2)),
    # the HLA's setting (hvac_hrl.HLA_LEARNER): the policy and its duals leave out terminal next states
    "dmpo_discrete-hla": Case("dmpo_discrete", *DISCRETE, DISCRETE_MPO_TRAINS, action_dim=(3, 2),
                              overrides={"policy_on_terminal": False}),
}
OBS, BATCH = 4, 8
SMALL = dict(critic_hidden=(8, 8), policy_hidden=(8, 8), num_samples=5, num_atoms=11, v_min=-4.0, v_max=4.0,
             dtype="float64", batch_size=BATCH, replay_size=64, min_replay=BATCH)


def test_the_oracles_projection_is_c51s():
    """The hat-function projection on a hand-worked case: every atom moves by half a step."""
    atoms = np.linspace(-2.0, 2.0, 5)
    projected = plain_projection(atoms, np.array([[0.0, 0.5, 0.5, 0.0, 0.0]]), np.array([0.5]),
                                 np.array([1.0]))
    np.testing.assert_allclose(projected, [[0.0, 0.25, 0.5, 0.25, 0.0]])
    # past the support's end: all the mass on the last atom
    np.testing.assert_allclose(plain_projection(atoms, np.full((1, 5), 0.2), np.array([9.0]),
                                                np.array([0.5])), [[0.0, 0.0, 0.0, 0.0, 1.0]])


COVERED_ELSEWHERE = {"sac"}   # presets whose losses their own test file checks


def test_every_preset_has_an_oracle():
    """A new preset in agents.PRESETS needs its entry in CASES, or its own tests (COVERED_ELSEWHERE)."""
    assert set(agents.PRESETS) - COVERED_ELSEWHERE <= {case.preset for case in CASES.values()}


def make(name, seed=0, **overrides):
    """The case's learner, its weights moved off their initial values (targets apart from the online
    networks, biases and layer-norm gains not 0 and 1, duals where the losses are not flat), and a replay
    of transitions (a quarter terminal) to update from."""
    case = CASES[name]
    learner = agents.make_learner(case.preset, OBS, case.action_dim, seed=seed,
                                  **dict(SMALL, **case.overrides, **overrides))
    rng = np.random.default_rng(100 + seed)
    for net in NETWORKS:
        for value in getattr(learner, net).params.values():
            value += rng.normal(scale=0.3, size=value.shape)
    for value in learner.duals.values():
        value[...] = rng.uniform(-1.0, 1.0, value.shape)
    size = learner.config.replay_size
    if learner.config.discrete:
        action = np.stack([rng.integers(0, n, size) for n in learner.heads], axis=1)
    else:
        action = rng.uniform(-1.0, 1.0, (size, learner.action_size))
    learner.observe(rng.normal(size=(size, OBS)), action, rng.normal(scale=1.5, size=size),
                    np.where(rng.random(size) < 0.25, 0.0, 0.9), rng.normal(size=(size, OBS)))
    return case, learner


def weights_of(learner):
    """Copies of the learner's weight arrays, read off it: {network: {name: array}, "duals": {...}}."""
    w = {net: {k: np.array(v, dtype=np.float64) for k, v in getattr(learner, net).params.items()}
         for net in NETWORKS}
    w["duals"] = {k: np.array(v, dtype=np.float64) for k, v in learner.duals.items()}
    return w


@pytest.fixture
def recorded(monkeypatch):
    """What the learner draws from its generator, recorded for the oracle: the batches replay sampled, and
    the normals agents.standard_normal drew (MPO's sampled actions; None for the other presets)."""
    drawn = {"batches": [], "noise": []}
    real_normal, real_sample = agents.standard_normal, agents.ReplayBuffer.sample

    def normal(rng, shape, dtype=np.float32):
        drawn["noise"].append(real_normal(rng, shape, dtype))
        return drawn["noise"][-1]

    def sample(replay, rng, batch_size):
        drawn["batches"].append(real_sample(replay, rng, batch_size))
        drawn["noise"].append(None)                     # replaced if this update draws normals
        return drawn["batches"][-1]
    monkeypatch.setattr(agents, "standard_normal", normal)
    monkeypatch.setattr(agents.ReplayBuffer, "sample", sample)
    return drawn


def learner_losses(learner, batch):
    """The learner's side: (stats, {"critic": grads, "policy": grads, dual key: grad}) of one batch."""
    losses = learner._losses_discrete if learner.config.discrete else learner._losses_continuous
    stats, critic_grads, policy_grads, dual_grads = losses(*batch)
    return stats, dict(dual_grads, critic=critic_grads, policy=policy_grads)


# ---------------------------------------------------------------------------
# The oracle's gradients and update step
# ---------------------------------------------------------------------------
def plain_gradients(case, w, cfg, batch, noise):
    """The gradient of each loss with respect to the parameters it trains (case.trains), the targets held:
    for a network a dict keyed like its weights, for a dual one array."""
    targets, grads = case.targets(w, cfg, batch, noise), {}
    for trained, loss_name in case.trains.items():
        part = next(f for f in case.losses if loss_name in f(w, cfg, batch, targets))

        def loss(part=part, loss_name=loss_name):
            return part(w, cfg, batch, targets)[loss_name]
        if trained in w:
            grads[trained] = {k: numeric_grad(loss, v) for k, v in w[trained].items()}
        else:
            grads[trained] = numeric_grad(loss, w["duals"][trained])
    return grads


class PlainAdam:
    """Adam with its bias correction (Kingma & Ba, 2015, in the form at the end of their section 2, as
    Sonnet and TensorFlow write it, where eps is the paper's eps-hat):
        m = b1 m + (1 - b1) g,  v = b2 v + (1 - b2) g^2,
        p = p - lr sqrt(1 - b2^t) / (1 - b1^t) m / (sqrt(v) + eps).
    """

    def __init__(self, lr):
        self.lr, self.t, self.m, self.v = lr, 0, {}, {}

    def step(self, params, grads):
        self.t += 1
        for k, g in grads.items():
            self.m[k] = ADAM_B1 * self.m.get(k, 0.0) + (1 - ADAM_B1) * g
            self.v[k] = ADAM_B2 * self.v.get(k, 0.0) + (1 - ADAM_B2) * g * g
            params[k] = params[k] - (self.lr * math.sqrt(1 - ADAM_B2 ** self.t) / (1 - ADAM_B1 ** self.t)
                                     * self.m[k] / (np.sqrt(self.v[k]) + ADAM_EPS))


def clipped(grads, max_norm):
    """A network's gradient scaled by min(1, max_norm / ||g||), ||g|| over all its arrays together
    (ACME: global-norm clipping); returns (gradient, ||g||)."""
    norm = math.sqrt(sum(float(np.sum(g * g)) for g in grads.values()))
    return {k: g * min(1.0, max_norm / norm) for k, g in grads.items()}, norm


class PlainLearner:
    """The oracle's copy of a learner's weights, stepped as update() should step them."""

    def __init__(self, case, learner):
        self.case, self.cfg, self.w, self.steps = case, learner.config, weights_of(learner), learner.steps
        self.opt = {"critic": PlainAdam(self.cfg.critic_lr), "policy": PlainAdam(self.cfg.policy_lr),
                    "duals": PlainAdam(self.cfg.dual_lr)}

    def update(self, batch, noise):
        """One learner step on ``batch`` with the normal draws ``noise``; returns each network's gradient
        norm before clipping."""
        cfg, w = self.cfg, self.w
        if self.steps % cfg.target_period == 0:            # the targets are copied before the step's losses
            w["critic_target"], w["policy_target"] = copy.deepcopy(w["critic"]), copy.deepcopy(w["policy"])
        self.steps += 1
        grads, norms = plain_gradients(self.case, w, cfg, batch, noise), {}
        for net in ("critic", "policy"):
            grads[net], norms[net] = clipped(grads[net], cfg.clip_norm)
            self.opt[net].step(w[net], grads[net])
        if w["duals"]:                                      # the duals' gradients are not clipped
            self.opt["duals"].step(w["duals"], {k: grads[k] for k in w["duals"]})
            w["duals"] = {k: np.maximum(v, DUAL_FLOOR) for k, v in w["duals"].items()}
        return norms


# ---------------------------------------------------------------------------
# The tests
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CASES))
def test_losses_and_their_gradients_are_the_plain_ones(name, recorded):
    """Every loss the learner reports is the plain one on the same batch and draws, and every gradient the
    learner computes is the plain loss's finite-difference gradient, array by array."""
    case, learner = make(name)
    batch = learner.replay.sample(np.random.default_rng(7), BATCH)
    if not learner.config.policy_on_terminal:
        assert 0 < np.sum(batch[3] > 0) < BATCH, "the batch would not test the rows left out"
    stats, analytic = learner_losses(learner, batch)
    w, noise = weights_of(learner), recorded["noise"][-1]
    plain = case.plain(w, learner.config, batch, noise)
    assert plain.keys() == stats.keys()                  # a stat the oracle does not check is a gap
    for stat, value in plain.items():
        assert stats[stat] == pytest.approx(value, rel=1e-9, abs=1e-12), stat
    numeric = plain_gradients(case, w, learner.config, batch, noise)
    assert analytic.keys() == numeric.keys()
    for trained, grad in numeric.items():
        pairs = ([(f"{trained}.{k}", analytic[trained][k], n) for k, n in grad.items()]
                 if isinstance(grad, dict) else [(trained, analytic[trained], grad)])
        for where, a, n in pairs:
            assert np.linalg.norm(n) > 0, f"{where}: the check would pass trivially"
            assert rel_error(a, n) < GRAD_TOL, (where, rel_error(a, n))


@pytest.mark.parametrize("name", list(CASES))
def test_two_updates_are_the_plain_gradient_steps(name, recorded):
    """Two update() calls move every parameter as the oracle's steps do. The first copies the targets
    (step 0 of target_period 2: they were apart), the second keeps them and takes Adam's moments of both
    steps; both clip the critic's gradient (clip_norm below its norm). The KL multipliers start at their
    floor, where the first step (its KL 0 after the copy) pushes them below it. A move may differ from the
    oracle's by 1e-5 of the learning rate: the oracle's gradients are finite differences (errors ~1e-10)."""
    case, learner = make(name, seed=1, target_period=2, clip_norm=0.05)
    for key, value in learner.duals.items():
        if key != "eta_param":
            value[...] = DUAL_FLOOR
    oracle, before = PlainLearner(case, learner), weights_of(learner)
    lr = {"critic": learner.config.critic_lr, "policy": learner.config.policy_lr,
          "duals": learner.config.dual_lr}
    for step in (1, 2):
        stats = learner.update()
        norms = oracle.update(recorded["batches"][-1], recorded["noise"][-1])
        assert norms["critic"] > learner.config.clip_norm, "the critic's gradient was not clipped"
        for net in ("critic", "policy"):
            assert stats[f"{net}_grad_norm"] == pytest.approx(norms[net], rel=1e-7), net
        after = weights_of(learner)
        for group, arrays in after.items():
            for key, value in arrays.items():
                moved, expected = value - before[group][key], oracle.w[group][key] - before[group][key]
                where = f"update {step}: {group}.{key}"
                if group.endswith("_target"):
                    np.testing.assert_array_equal(value, oracle.w[group][key], err_msg=where)
                    assert (step == 1) == bool(np.any(moved)), f"{where}: copied at step 1 only"
                    continue
                if group != "duals":
                    assert np.max(np.abs(expected)) > 0, f"{where} did not move"
                elif step == 1 and key != "eta_param":
                    assert np.all(oracle.w[group][key] == DUAL_FLOOR), f"{where}: the floor is not tested"
                assert np.max(np.abs(moved - expected)) <= 1e-5 * lr[group], where
        before = after
