"""One small NumPy actor-critic core that is DMPO, DDPG and D4PG (and discrete MPO, and SAC).

The paper trains every learned agent with ACME (Hoffman et al., 2020): DMPO for
the hierarchical, multi-agent and flat agents, DDPG and D4PG as flat baselines.
Here the three are one learner that differs in two choices only:

    preset          critic                        policy update
    ddpg            scalar TD                     deterministic policy gradient (DPG)
    d4pg            categorical (51 atoms), n-step DPG
    dmpo            categorical                   MPO, diagonal Gaussian policy
    dmpo_discrete   categorical, every action     MPO, categorical policy (exact E-step)
    sac             two scalar critics, soft TD   SAC, tanh-squashed Gaussian, learned temperature

SAC (Haarnoja et al., 2018, "Soft Actor-Critic Algorithms and Applications", arXiv:1812.05905) is not in
the paper: it is the flat baseline a user would pick instead, so the same core has it too.

Contents, in reading order:
    layers        forward and backward side by side: linear, layer norm, tanh, ELU, ReLU
    MLP, Adam     the networks (``forward``/``backward`` for training, ``infer`` without caches for
                  target networks and acting) and their optimizer
    replay        a preallocated ring of (obs, action, reward, discount, next_obs)
    losses        TD, categorical projection + cross-entropy, DPG, MPO: one E-step with its dual variable
                  eta (``mpo_e_step``) and an M-step for each policy (Gaussian, categorical);
                  SAC: the squashed Gaussian (forward and backward), soft target, policy and temperature
    Learner       act / observe / update / save, built from a LearnerConfig preset
    checkpoints   ``load_learner`` and its checks (files.py writes every file of the project)
    plumbing      ``use_fast_allocator``, a glibc setting that doubles the learner's speed

Shapes: B batch, N sampled actions, A action dimensions, H heads, J joint actions, K atoms,
O observation size. Everything is float32 for speed; the gradient tests run the same code in float64.
"""
from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass

import numpy as np

import checks
import files


class NonFiniteError(FloatingPointError):
    """A loss, gradient or parameter became NaN or inf;
    the message names the learner, the value and the step."""


# ---------------------------------------------------------------------------
# Layers: forward returns (out, cache); backward takes (dout, cache)
# ---------------------------------------------------------------------------
def linear_forward(x, W, b):
    """y = x W + b.  x (..., I), W (I, J), b (J,) -> y (..., J)."""
    y = x @ W
    y += b
    return y, x


def linear_backward(dy, x, W, param_grads: bool = True):
    """Gradients of y = x W + b: returns dx (..., I), dW (I, J), db (J,) (None, None without param_grads)."""
    if not param_grads:
        return dy @ W.T, None, None
    x2, dy2 = x.reshape(-1, x.shape[-1]), dy.reshape(-1, dy.shape[-1])
    return dy @ W.T, x2.T @ dy2, dy2.sum(axis=0)


LN_EPS = 1e-5  # layer-norm variance floor (Sonnet's default is 1e-5)


# speed: plain form x.mean(axis=-1, keepdims=True);
# tests/test_agents.py::test_speed_paths_equal_their_plain_forms checks they agree
def _mean_last(x):
    """Mean over the last axis, kept (a matrix-vector product: faster than .mean on 2 cores)."""
    return (x @ np.full(x.shape[-1], 1.0 / x.shape[-1], x.dtype))[..., None]


def layernorm_forward(x, gamma, beta):
    """y = gamma * (x - mean) / sqrt(var + eps) + beta over the last axis (Ba et al., 2016)."""
    normed = x - _mean_last(x)                                    # centred, then scaled in place
    inv_std = 1.0 / np.sqrt(_mean_last(normed * normed) + LN_EPS)
    normed *= inv_std
    y = normed * gamma
    y += beta
    return y, (normed, inv_std)


def layernorm_backward(dy, cache, gamma):
    """Gradients of layer norm: returns dx, dgamma, dbeta."""
    normed, inv_std = cache
    dnormed = dy * gamma
    dx = inv_std * (dnormed - _mean_last(dnormed) - normed * _mean_last(dnormed * normed))
    flat = dy.reshape(-1, dy.shape[-1])
    return dx, (flat * normed.reshape(flat.shape)).sum(axis=0), flat.sum(axis=0)


def tanh_forward(x):
    y = np.tanh(x)
    return y, y


def tanh_backward(dy, y):
    return dy * (1.0 - y * y)


_ZEROS = {}   # dtype -> one read-only buffer of zeros, grown as needed (see shared_zeros)


# speed: plain form the scalar 0.0 (np.minimum(x, 0.0));
# tests/test_agents.py::test_elu_is_its_definition_and_the_shared_zeros_stay_zero checks they agree
def shared_zeros(x):
    """Zeros of x's shape and dtype: a read-only view of one buffer shared by all calls (allocated only
    when a larger size is first asked for), for use as an input, never as ``out``.

    ``np.minimum(x, shared_zeros(x))`` is the same as ``np.minimum(x, 0.0)`` and about 3x faster:
    NumPy 2's minimum and maximum with a scalar take a slower loop than with an array of the same
    shape (measured in docs/HISTORY.md, "Speed": 100 vs 35 us on a (4096, 64) float32 array).
    """
    buffer = _ZEROS.get(x.dtype)
    if buffer is None or buffer.size < x.size:
        buffer = np.zeros(max(x.size, 1 << 18), x.dtype)
        buffer.flags.writeable = False
        _ZEROS[x.dtype] = buffer
    return buffer[:x.size].reshape(x.shape)


def elu_forward(x):
    """ELU(x) = x for x > 0, exp(x) - 1 otherwise (Clevert et al., 2016) = max(x, expm1(min(x, 0))),
    as expm1(x) > x for every x != 0."""
    negative_part = np.minimum(x, shared_zeros(x))
    np.expm1(negative_part, out=negative_part)
    return np.maximum(x, negative_part), negative_part


def elu_backward(dy, negative_part):
    """dELU/dx = 1 for x > 0, exp(x) otherwise; both are expm1(min(x, 0)) + 1."""
    return dy * (negative_part + 1.0)


def relu_forward(x):
    return np.maximum(x, shared_zeros(x)), x > 0


def relu_backward(dy, positive):
    return dy * positive


ACTIVATIONS = {"tanh": (tanh_forward, tanh_backward), "elu": (elu_forward, elu_backward),
               "relu": (relu_forward, relu_backward)}


# ---------------------------------------------------------------------------
# MLP and Adam
# ---------------------------------------------------------------------------
class MLP:
    """ACME's LayerNormMLP: Linear -> LayerNorm -> tanh, then (Linear -> ELU)*, then a Linear head.

    Args:
        sizes: layer widths, input first, output last, e.g. (O + A, 64, 64, K).
        rng: the generator for the initial weights (truncated normal, std 1/sqrt(fan_in), as Sonnet).
        layer_norm: the LayerNorm + tanh after the first layer (else the first layer uses ``activation``).
        activation: of the later hidden layers, one of tanh, elu, relu.
        dtype: float32 for training, float64 for gradient checks.
        final_scale: multiplies the head's initial weights (small heads start near uniform/zero).
    """

    def __init__(self, sizes, rng: np.random.Generator, layer_norm: bool = True, activation: str = "elu",
                 dtype=np.float32, final_scale: float = 1.0):
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.sizes, self.dtype = tuple(int(s) for s in sizes), dtype
        self.params, self.ops = {}, []
        last = len(self.sizes) - 2
        for i, (fan_in, fan_out) in enumerate(zip(self.sizes[:-1], self.sizes[1:])):
            w = np.clip(rng.standard_normal((fan_in, fan_out)), -2.0, 2.0) / math.sqrt(fan_in)
            self.params[f"W{i}"] = (w * (final_scale if i == last else 1.0)).astype(dtype)
            self.params[f"b{i}"] = np.zeros(fan_out, dtype)
            self.ops.append(("linear", i))
            if i == last:
                break
            if i == 0 and layer_norm:
                self.params["ln_g"], self.params["ln_b"] = np.ones(fan_out, dtype), np.zeros(fan_out, dtype)
                self.ops += [("layernorm", 0), ("tanh", 0)]
            else:
                self.ops.append((activation, i))
        self.params = FlatViews(self.params)

    @property
    def flat(self):
        """All parameters end to end, one 1-D array; ``params`` are views of it (write them in place)."""
        return self.params.flat

    def forward(self, x, start: int = 0, stop: int | None = None):
        """y, caches = forward(x) through ``ops[start:stop]``: ``start`` skips the first ops (a first layer
        computed outside), ``stop=-1`` leaves out the head (a head computed outside)."""
        caches = []
        for layer, i in self.ops[start:stop]:
            if layer == "linear":
                x, cache = linear_forward(x, self.params[f"W{i}"], self.params[f"b{i}"])
            elif layer == "layernorm":
                x, cache = layernorm_forward(x, self.params["ln_g"], self.params["ln_b"])
            else:
                x, cache = ACTIVATIONS[layer][0](x)
            caches.append(cache)
        return x, caches

    def __call__(self, x):
        return self.infer(x)

    # speed: plain form self.forward(x)[0];
    # tests/test_agents_grad.py::test_infer_and_the_tiled_critic_give_forwards_numbers checks they agree
    def infer(self, x, start: int = 0, centred: bool = False):
        """The output of ``forward`` without caches, in place where it can be: for target networks and
        acting, which never run backward. With ``start`` > 0, ``x`` is overwritten; ``centred`` says it is
        already centred for the layer norm."""
        for layer, i in self.ops[start:]:
            if layer == "linear":
                x = x @ self.params[f"W{i}"]
                x += self.params[f"b{i}"]
            elif layer == "layernorm":
                if not centred:
                    x -= _mean_last(x)
                x *= 1.0 / np.sqrt(_mean_last(x * x) + LN_EPS)
                x *= self.params["ln_g"]
                x += self.params["ln_b"]
            elif layer == "tanh":
                np.tanh(x, out=x)
            elif layer == "elu":
                negative_part = np.minimum(x, shared_zeros(x))
                np.expm1(negative_part, out=negative_part)
                np.maximum(x, negative_part, out=x)
            else:
                np.maximum(x, shared_zeros(x), out=x)
        return x

    def backward(self, dy, caches, start: int = 0, param_grads: bool = True, stop: int | None = None):
        """Gradients of forward (run with the same ``start`` and ``stop``): returns (dx, grads), grads keyed
        like ``params``. ``param_grads=False`` returns only dx (grads empty), e.g. dQ/da for DPG.
        """
        grads = {}
        for (layer, i), cache in zip(reversed(self.ops[start:stop]), reversed(caches)):
            if layer == "linear":
                dy, dW, db = linear_backward(dy, cache, self.params[f"W{i}"], param_grads)
                if param_grads:
                    grads[f"W{i}"], grads[f"b{i}"] = dW, db
            elif layer == "layernorm":
                dy, dg, db = layernorm_backward(dy, cache, self.params["ln_g"])
                if param_grads:
                    grads["ln_g"], grads["ln_b"] = dg, db
            else:
                dy = ACTIVATIONS[layer][1](dy, cache)
        return dy, grads

    def copy_from(self, other: "MLP"):
        self.flat[...] = other.flat

    def average_from(self, other: "MLP", tau: float):
        """Polyak averaging of a target network: params <- tau * other + (1 - tau) * params, tau in (0, 1];
        tau = 1 is ``copy_from`` exactly (ACME's periodic copy), SAC's 0.005 (Haarnoja et al., 2018,
        Table 1) a slow average."""
        if tau == 1.0:
            self.copy_from(other)
            return
        flat = self.flat
        step = other.flat - flat
        step *= self.dtype(tau)
        flat += step


class FlatViews(dict):
    """A dict of arrays (all of one dtype) that are views of one 1-D buffer, ``.flat``, end to end.

    Code that reads or writes one array uses its view, in place (``params["W0"][...] = ...``; binding a
    new array to a key would detach it from the buffer); the optimizer, the gradient clipping, the
    finiteness check and the target copy then run once over the whole buffer, not once per array (a
    network has 8-10 small arrays; docs/HISTORY.md, "Speed": per-call overhead, not arithmetic).
    Copies made by ``copy.deepcopy`` or ``pickle`` are views of one new buffer too (NumPy alone would
    copy each view into an array of its own).
    """

    def __init__(self, arrays: dict):
        dtypes = {np.asarray(a).dtype for a in arrays.values()}
        if len(dtypes) > 1:
            raise ValueError(f"FlatViews needs arrays of one dtype, got {sorted(map(str, dtypes))}")
        self.flat = np.empty(sum(np.size(a) for a in arrays.values()), dtypes.pop() if dtypes else np.float64)
        start = 0
        for key, array in arrays.items():
            view = self.flat[start:start + np.size(array)].reshape(np.shape(array))
            view[...] = array
            super().__setitem__(key, view)
            start += view.size

    def __reduce__(self):
        return FlatViews, (dict(self),)


def flatten_like(grads: dict, views: FlatViews) -> np.ndarray:
    """The arrays of ``grads`` end to end in the order of ``views``, one 1-D array like ``views.flat``;
    ``grads`` must hold every key of ``views`` and nothing else, each of its view's shape."""
    if grads.keys() != views.keys():
        raise ValueError(f"gradients for {sorted(grads)}, parameters {sorted(views)}")
    for key, view in views.items():
        if grads[key].shape != view.shape:
            raise ValueError(f"gradient {key} has shape {grads[key].shape}, its parameter {view.shape}")
    return np.concatenate([grads[key].ravel() for key in views]) if views else np.zeros(0)


def global_norm(grads) -> float:
    """||g|| of a flat gradient (flatten_like)."""
    return math.sqrt(float(np.vdot(grads, grads)))


def clip_by_global_norm(grads, max_norm: float) -> tuple:
    """Scale a flat gradient by min(1, max_norm / ||g||), ||g|| over every array of a network together
    (ACME: 40). Returns (gradient, ||g|| before clipping)."""
    norm = global_norm(grads)
    if norm > max_norm:
        grads = grads * np.asarray(max_norm / norm, grads.dtype)
    return grads, norm


class Adam:
    """Adam (Kingma & Ba, 2015) over the parameters of a FlatViews, updated in place; eps 1e-8 as Sonnet, in
    the form of Kingma & Ba's §2 end (eps beside sqrt(v), not sqrt(v_hat): docs/DEVIATIONS.md, deviation 20).
    Its moments are FlatViews keyed like the parameters (``m.flat``, ``v.flat``)."""

    def __init__(self, params: FlatViews, lr: float, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8):
        self.lr, self.b1, self.b2, self.eps = lr, b1, b2, eps
        self.m = FlatViews({k: np.zeros_like(v) for k, v in params.items()})
        self.v = FlatViews({k: np.zeros_like(v) for k, v in params.items()})
        self.t = 0

    def step(self, flat_params, flat_grads):
        """One step of ``flat_params`` (a FlatViews' ``.flat``) along ``flat_grads`` (flatten_like)."""
        self.t += 1
        correction = math.sqrt(1.0 - self.b2 ** self.t) / (1.0 - self.b1 ** self.t)
        step = self.lr * correction
        # in place, the same arithmetic as the formula in order:
        # m += (1 - b1)(g - m); v += (1 - b2)(g^2 - v);
        # p -= (lr c) m / (sqrt(v) + eps)
        m, v, g = self.m.flat, self.v.flat, flat_grads
        scratch = g - m
        scratch *= 1.0 - self.b1
        m += scratch
        np.multiply(g, g, out=scratch)
        scratch -= v
        scratch *= 1.0 - self.b2
        v += scratch
        denominator = np.sqrt(v)
        denominator += self.eps
        np.multiply(step, m, out=scratch)
        scratch /= denominator
        flat_params -= scratch

    def state(self, prefix: str) -> dict:
        out = {f"{prefix}.t": np.array(self.t)}
        out.update({f"{prefix}.m.{k}": v for k, v in self.m.items()})
        out.update({f"{prefix}.v.{k}": v for k, v in self.v.items()})
        return out

    def load(self, prefix: str, data):
        self.t = int(data[f"{prefix}.t"])
        for k in self.m:
            self.m[k][...] = data[f"{prefix}.m.{k}"]
            self.v[k][...] = data[f"{prefix}.v.{k}"]


# ---------------------------------------------------------------------------
# Replay: one code path for 1-step, n-step and variable-duration (SMDP) transitions
# ---------------------------------------------------------------------------
class ReplayBuffer:
    """A preallocated ring of transitions (obs, action, reward, discount, next_obs).

    ``discount`` already holds gamma^k * (1 - terminal) for a transition that
    spans k steps, and ``reward`` the discounted sum of its k rewards, so the
    learner's target is always ``reward + discount * V(next_obs)``: the same
    for 1-step, n-step and a high-level agent's k-step option. Oldest entries
    are overwritten first; sampling is uniform with replacement.
    """

    def __init__(self, capacity: int, obs_dim: int, action_shape: tuple, action_dtype=np.float32,
                 dtype=np.float32):
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity, self.size, self.cursor = int(capacity), 0, 0
        self.obs = np.zeros((capacity, obs_dim), dtype)
        self.next_obs = np.zeros((capacity, obs_dim), dtype)
        self.action = np.zeros((capacity,) + tuple(action_shape), action_dtype)
        self.reward = np.zeros(capacity, dtype)
        self.discount = np.zeros(capacity, dtype)

    def add(self, obs, action, reward, discount, next_obs):
        """Add a batch of transitions (leading axis B); rewards must be finite and discounts in [0, 1]."""
        reward, discount = np.asarray(reward), np.asarray(discount)
        if not np.isfinite(reward).all():
            raise ValueError("replay: rewards must be finite")
        if not ((discount >= 0.0) & (discount <= 1.0)).all():          # False for NaN too
            raise ValueError(f"replay: discounts must be in [0, 1] (gamma^k (1 - terminal)), got "
                             f"{discount[~((discount >= 0.0) & (discount <= 1.0))][:3].tolist()}")
        n = len(reward)
        index = (self.cursor + np.arange(n)) % self.capacity
        self.obs[index], self.action[index], self.next_obs[index] = obs, action, next_obs
        self.reward[index], self.discount[index] = reward, discount
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int) -> tuple:
        index = rng.integers(0, self.size, batch_size)
        return (self.obs[index], self.action[index], self.reward[index], self.discount[index],
                self.next_obs[index])


def n_step_transitions(obs, actions, rewards, n: int, gamma: float, terminated: bool = False,
                       stops=None) -> tuple:
    """n-step transitions from a trajectory, one starting at every step.

    Args:
        obs: (T+1, O) observations o_0..o_T, actions (T, ...), rewards (T,); or, for
            B trajectories run side by side, (T+1, B, O), (T, B, ...) and (T, B).
        n: steps per transition (1 = ordinary TD).
        gamma: the discount per step.
        terminated: True if o_T is a terminal state. A time-limit truncation
            (False) bootstraps from o_T; a termination does not.
        stops: optional, rewards' shape, bool: ``stops[t]`` True ends every transition that spans step t
            at o_{t+1} (it bootstraps from there), e.g. where a high level decides anew.
    Returns:
        (obs, action, reward, discount, next_obs), one row per start step (time
        and batch flattened together, time first): reward = sum_{i<k} gamma^i r_{t+i}, discount = gamma^k
        (0 if the k steps reach a terminal state), next_obs = o_{t+k}, where
        k = min(n, T - t) (and, with ``stops``, no step past the first stop at or after t).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    obs, actions, rewards = np.asarray(obs), np.asarray(actions), np.asarray(rewards, dtype=float)
    T = len(rewards)
    if len(obs) != T + 1 or len(actions) != T:
        raise ValueError(f"need T+1 observations and T actions for T = {T} rewards, got {len(obs)} and "
                         f"{len(actions)}")
    if stops is not None:
        return _n_step_with_stops(obs, actions, rewards, n, gamma, terminated, np.asarray(stops, dtype=bool))
    out_reward = np.zeros_like(rewards)
    out_discount = np.zeros_like(rewards)
    end = np.minimum(np.arange(T) + n, T)
    for t in range(T):
        k = end[t] - t
        out_reward[t] = np.tensordot(gamma ** np.arange(k), rewards[t:end[t]], axes=(0, 0))
        out_discount[t] = 0.0 if (terminated and end[t] == T) else gamma ** k
    if rewards.ndim == 1:
        return obs[:-1], actions, out_reward, out_discount, obs[end]
    flat = lambda x: x.reshape((-1,) + x.shape[2:])        # (T, B, ...) -> (T * B, ...)
    return flat(obs[:-1]), flat(actions), flat(out_reward), flat(out_discount), flat(obs[end])


def _n_step_with_stops(obs, actions, rewards, n, gamma, terminated, stops) -> tuple:
    """n_step_transitions where ``stops`` cut the windows (see there); every array time-major."""
    T = len(rewards)
    if stops.shape != rewards.shape:
        raise ValueError(f"stops must have the rewards' shape {rewards.shape}, got {stops.shape}")
    end = np.empty(rewards.shape, dtype=np.int64)
    after = np.full(rewards.shape[1:], T, dtype=np.int64)     # o index where the next stop ends a window
    for t in range(T - 1, -1, -1):
        after = np.where(stops[t], t + 1, after)
        end[t] = np.minimum(after, t + n)
    padded = np.concatenate([rewards, np.zeros((n,) + rewards.shape[1:])])
    out_reward, out_discount = np.zeros_like(rewards), np.zeros_like(rewards)
    steps = np.arange(n).reshape((n,) + (1,) * (rewards.ndim - 1))
    for t in range(T):
        k = end[t] - t
        out_reward[t] = np.sum(np.where(steps < k, gamma ** steps * padded[t:t + n], 0.0), axis=0)
        out_discount[t] = np.where(terminated & (end[t] == T), 0.0, gamma ** k)
    if rewards.ndim == 1:
        return obs[:-1], actions, out_reward, out_discount, obs[end]
    next_obs = obs[end, np.arange(rewards.shape[1])[None, :]]
    flat = lambda x: x.reshape((-1,) + x.shape[2:])
    return flat(obs[:-1]), flat(actions), flat(out_reward), flat(out_discount), flat(next_obs)


# ---------------------------------------------------------------------------
# Losses. Each returns the loss and its gradients; each names its equation.
# ---------------------------------------------------------------------------
def softplus(x):
    return np.logaddexp(0.0, x)


DUAL_EPSILON = 1e-8     # ACME's _MPO_FLOAT_EPSILON: a dual is softplus(parameter) + 1e-8 > 0
DUAL_PARAM_FLOOR = -18.0  # ACME: the duals' parameters are floored here after every step


def positive_dual(parameter):
    """An MPO dual (eta or a KL multiplier alpha) from its unconstrained parameter (ACME: softplus, not
    exp)."""
    return softplus(parameter) + DUAL_EPSILON


def sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def log_softmax(logits, axis=-1):
    shifted = logits - logits.max(axis=axis, keepdims=True)
    return shifted - np.log(np.exp(shifted).sum(axis=axis, keepdims=True))


def softmax(logits, axis=-1):
    """softmax over ``axis``, shifted by its maximum so exp cannot overflow."""
    exp = logits - logits.max(axis=axis, keepdims=True)
    np.exp(exp, out=exp)
    exp /= exp.sum(axis=axis, keepdims=True)
    return exp


# speed: plain form softmax(logits) (exp / sum);
# tests/test_agents_grad.py::test_softmax_last_is_softmax_even_where_exp_would_overflow checks they agree
def softmax_terms(logits, by_max: bool = False):
    """softmax over the last axis as (exp, total), softmax = exp / total[..., None], for the critics'
    (..., K) atom logits. Along a short last axis NumPy's max and sum are slow, so the shift is the
    mean (a matrix-vector product; softmax does not depend on the shift) and the sum a product with
    ones. exp overflows only if a logit exceeds its row's mean by ~88 (float32); then, or if ``by_max``,
    the rows are computed with the maximum as the shift (every exp <= 1).
    """
    ones = np.ones(logits.shape[-1], logits.dtype)
    if not by_max:
        exp = logits - _mean_last(logits)
        with np.errstate(over="ignore"):             # an overflow is detected below and recomputed
            np.exp(exp, out=exp)
            total = exp @ ones
        if np.isfinite(total).all():
            return exp, total
    exp = logits - logits.max(axis=-1, keepdims=True)
    np.exp(exp, out=exp)
    return exp, exp @ ones


# speed: plain form softmax(logits);
# tests/test_agents_grad.py::test_softmax_last_is_softmax_even_where_exp_would_overflow checks they agree
def softmax_last(logits):
    """softmax over the last axis: the same function as ``softmax``, computed faster (softmax_terms).
    Not bit-identical to ``softmax`` (sums reordered)."""
    exp, total = softmax_terms(logits)
    exp /= total[..., None]
    return exp


# speed: plain form p = softmax(logits), (p @ atoms, einsum('bm,bmk->bk', weights, p));
# tests/test_agents.py::test_categorical_mixture_is_the_softmax_mixture_and_its_means checks they agree
def categorical_mixture(logits, weights, atoms):
    """Expected values of M categorical distributions per row, and their weighted mixture.

    Args:
        logits (B, M, K): M distributions over the K ``atoms`` per row (probabilities softmax over K);
        weights (B, M): each distribution's weight in its row's mixture.
    Returns:
        (Q (B, M) = sum_k p_k z_k, mixture (B, K) = sum_m w_m p_m). With p = exp / total (softmax_terms)
        the division is folded into the two products, Q = (exp z) / total and mixture = (w / total) exp,
        a batch of (1, M) x (M, K) products: the (B, M, K) probabilities are never formed.
    """
    exp, total = softmax_terms(logits)
    with np.errstate(over="ignore", invalid="ignore"):     # an overflow is detected below and recomputed
        q = (exp @ atoms) / total
    if not np.isfinite(q).all():
        # exp z overflows before exp does: in float32 a logit ~88 - ln|z| above its row's mean (~83 at
        # ACME's support of 150) keeps the total finite but not exp z. Found by a 1M-step training whose
        # HLA critic grew that confident: its Q was inf where the softmax's was 150.
        exp, total = softmax_terms(logits, by_max=True)
        q = (exp @ atoms) / total
    mixture = ((weights / total)[:, None, :] @ exp)[:, 0]
    return q, mixture


# speed: plain form rng.standard_normal(shape) (the same distribution, other draws);
# tests/test_agents.py::test_box_muller_normals_are_standard_normal_and_repeatable checks its moments
def standard_normal(rng: np.random.Generator, shape, dtype=np.float32):
    """N(0, 1) samples by the Box-Muller transform (Box & Muller, 1958) of ``rng``'s uniforms:
    z = sqrt(-2 log u1) (cos, sin)(2 pi u2). 2-4x faster here than ``rng.standard_normal`` in float32
    at the MPO target's 16 x 256 x 4 samples per update (64 vs 150-240 us); from float32 uniforms the
    tails end at sqrt(2 log 2^24) = 5.8 sigma (probability 8e-9). Acting keeps ``rng.standard_normal``:
    it draws a few dozen numbers a step, where the two cost the same."""
    dtype = np.dtype(dtype).type
    size = math.prod(shape)
    half = (size + 1) // 2
    u = rng.random((2, half), dtype=dtype)
    radius = np.sqrt(-2.0 * np.log1p(-u[0]))         # 1 - u1 is in (0, 1]: log never sees 0
    angle = u[1] * dtype(2.0 * math.pi)
    out = np.empty(2 * half, dtype)
    np.multiply(radius, np.cos(angle), out=out[:half])
    np.multiply(radius, np.sin(angle), out=out[half:])
    return out[:size].reshape(shape)


def td_loss(q, target):
    """Scalar TD (DDPG): L = mean_b 0.5 (Q(s, a) - y)^2, y = r + d Q'(s', mu'(s')). Returns (L, dL/dq)."""
    error = q - target
    return float(0.5 * np.mean(error * error)), error / len(q)


def categorical_projection(atoms, probs, rewards, discounts):
    """Project the distribution of r + d Z onto the fixed support ``atoms`` (C51; Bellemare et al., 2017).

    Each shifted atom z'_j = clip(r + d z_j, v_min, v_max) gives its mass p_j to
    support atom i with the hat-function weight max(0, 1 - |z'_j - z_i| / dz)
    (ACME's l2_project). On a uniform support that weight is nonzero for the
    two atoms around z'_j only; an atom that lands exactly on a support point
    gives all its mass to that point, so no mass is lost.

    Args:
        atoms (K,) uniform support; probs (B, K); rewards (B,); discounts (B,).
    Returns:
        (B, K) projected probabilities.
    """
    B, K = probs.shape
    v_min, v_max = atoms[0], atoms[-1]
    dz = (v_max - v_min) / (K - 1)
    shifted = np.clip(rewards[:, None] + discounts[:, None] * atoms[None, :], v_min, v_max)
    position = (shifted - v_min) / dz                       # in [0, K-1]
    lower = np.minimum(np.floor(position), K - 2).astype(np.int64)
    upper_weight = position - lower                          # hat weight of atom lower + 1
    rows = (np.arange(B) * K)[:, None]
    out = np.bincount((rows + lower).ravel(), (probs * (1.0 - upper_weight)).ravel(), B * K)
    out += np.bincount((rows + lower + 1).ravel(), (probs * upper_weight).ravel(), B * K)
    return out.reshape(B, K).astype(probs.dtype)


def categorical_cross_entropy(logits, target_probs):
    """Distributional TD (D4PG, DMPO): L = -mean_b sum_k target_k log softmax(logits)_k.

    The target is a projected distribution (no gradient). Returns (L, dL/dlogits).
    """
    log_p = log_softmax(logits)
    loss = -float(np.mean(np.sum(target_probs * log_p, axis=-1)))
    return loss, (np.exp(log_p) - target_probs) / len(logits)


def dpg_action_gradient(dq_da, batch_size: int):
    """DPG (Silver et al., 2014): L = -mean_b Q(s, mu(s)), so dL/da = -dQ/da / B at a = mu(s)."""
    return -dq_da / batch_size


def mpo_e_step(q, eta: float, epsilon: float, log_prior=None, axis: int = 0):
    """MPO's E-step and the dual of its eta (Abdolmaleki et al., 2018, eq. 7-8), for both policies.

    The improved policy is q(a|s) ∝ pi_target(a|s) exp(Q(s, a) / eta). Its weights and the dual
        g(eta) = eta epsilon + eta mean_b log sum_a pi_target(a|s) exp(Q(s, a) / eta)
    keep KL(q || pi_target) near epsilon. Over N actions sampled from pi_target (Gaussian MPO) the
    prior is 1/N each (``log_prior`` None): weights softmax_i(Q_ib / eta) and the sum a mean over i.
    Over every action of a categorical policy (exact E-step) ``log_prior`` is log pi_target.

    Args:
        q: Q-values, actions along ``axis``: (N, B) sampled actions (axis 0) or (B, J) joint actions (axis 1).
        eta: > 0, the E-step's dual variable (the MPO paper calls it a temperature); epsilon: the KL bound.
        log_prior: log pi_target(a|s), q's shape, or None for N samples of pi_target.
    Returns:
        (weights q(a|s), q's shape; g(eta);
        dg/deta = epsilon + mean_b log sum_a ... - mean_b sum_a w Q / eta).
    """
    scaled = q / eta
    logits = scaled if log_prior is None else log_prior + scaled
    top = logits.max(axis=axis, keepdims=True)
    exp = np.exp(logits - top)
    total = exp.sum(axis=axis, keepdims=True)
    weights = exp / total
    log_sum = np.squeeze(np.log(total) + top, axis=axis)                    # (B,)
    if log_prior is None:
        log_sum = log_sum - math.log(q.shape[axis])                          # a mean over the N samples
    mean_log_sum = float(np.mean(log_sum))
    dual = eta * epsilon + eta * mean_log_sum
    d_dual = epsilon + mean_log_sum - float(np.mean(np.sum(weights * scaled, axis=axis)))
    return weights, dual, d_dual


def gaussian_mpo_loss(actions, weights, mean, std, target_mean, target_std, alpha_mean, alpha_std):
    """MPO M-step for a diagonal Gaussian with decoupled KL constraints (Abdolmaleki et al., 2018b).

    L_mean = -mean_b sum_i w_ib log N(a_ib | mu, sigma_target)      (the mean moves, std held)
    L_std  = -mean_b sum_i w_ib log N(a_ib | mu_target, sigma)      (the std moves, mean held)
    KL_mean_d = mean_b KL(N(mu_t, s_t) || N(mu, s_t))_d = mean_b (mu - mu_t)^2 / (2 s_t^2)
    KL_std_d  = mean_b KL(N(mu_t, s_t) || N(mu_t, s))_d = mean_b log(s / s_t) + s_t^2 / (2 s^2) - 1/2
    L = L_mean + L_std + sum_d (alpha_mean_d KL_mean_d + alpha_std_d KL_std_d)   (alphas held fixed)

    Args:
        actions (N, B, A) sampled from the target policy; weights (N, B) from the E-step;
        mean, std (B, A) online; target_mean, target_std (B, A); alpha_mean, alpha_std (A,).
    Returns:
        (L, dL/dmean, dL/dstd, KL_mean (A,), KL_std (A,)).
    """
    B = mean.shape[0]
    w = weights[..., None]
    weighted_mean_diff = w * (actions - mean)                  # w (a - mu)            (N, B, A)
    diff_target = actions - target_mean                        # a - mu_target
    sum_w_mean_diff = weighted_mean_diff.sum(axis=0)           # sum_i w (a - mu)     (B, A)
    sum_w_mean_sq = np.sum(weighted_mean_diff * (actions - mean), axis=0)
    sum_w_target_sq = np.sum(w * (diff_target * diff_target), axis=0)
    sum_w = weights.sum(axis=0)[:, None]                       # 1 per state, kept exact
    target_var, var = target_std * target_std, std * std
    log_norm = 0.5 * math.log(2 * math.pi)
    # -log N(a | m, s) = (a - m)^2 / (2 s^2) + log s + log sqrt(2 pi), weighted and summed over i
    loss_mean = np.sum(0.5 * sum_w_mean_sq / target_var + sum_w * (np.log(target_std) + log_norm)) / B
    loss_std = np.sum(0.5 * sum_w_target_sq / var + sum_w * (np.log(std) + log_norm)) / B
    d_mean = -sum_w_mean_diff / target_var / B
    d_std = -(sum_w_target_sq / (var * std) - sum_w / std) / B
    mean_gap = mean - target_mean
    kl_mean = np.mean(mean_gap * mean_gap / (2 * target_var), axis=0)
    kl_std = np.mean(np.log(std / target_std) + target_var / (2 * var) - 0.5, axis=0)
    loss = float(loss_mean + loss_std + np.sum(alpha_mean * kl_mean) + np.sum(alpha_std * kl_std))
    d_mean = d_mean + alpha_mean * mean_gap / target_var / B
    d_std = d_std + alpha_std * (1.0 / std - target_var / (var * std)) / B
    return loss, d_mean, d_std, kl_mean, kl_std


def kl_dual(alpha, epsilon: float, kl):
    """Lagrange multiplier's dual: L_alpha = sum_d alpha_d (epsilon - KL_d), KL held fixed.
    Returns (L, dL/dalpha)."""
    return float(np.sum(alpha * (epsilon - kl))), epsilon - kl


def categorical_mpo_loss(log_prior, q, logits_heads, target_logits_heads, heads, eta, epsilon,
                         alpha, epsilon_kl):
    """MPO for a categorical policy over every joint action (exact E-step), product of heads.

    E-step over all actions a (no sampling): q(a|s) ∝ pi_target(a|s) exp(Q(s, a) / eta),
        dual g(eta) = eta epsilon + eta mean_b log sum_a pi_target(a|s) exp(Q(s, a) / eta).
    M-step: L = -mean_b sum_h sum_{a_h} q_h(a_h) log pi_h(a_h) + sum_h alpha_h KL_h,
        KL_h = mean_b KL(pi_target,h || pi_h), q_h the marginal of q on head h.

    Args:
        log_prior: (B, J) log pi_target of each joint action (J = prod(heads)).
        q: (B, J) expected Q of each joint action (target critic).
        logits_heads / target_logits_heads: (B, sum(heads)) online / target policy logits.
        heads: head sizes; eta: the E-step's dual, epsilon its KL bound; alpha: (H,) KL multipliers;
            epsilon_kl: their bound.
    Returns:
        (L, g(eta), dg/deta, dL/dlogits (B, sum(heads)), KL (H,)).
    """
    B = q.shape[0]
    posterior, dual, d_dual = mpo_e_step(q, eta, epsilon, log_prior, axis=1)   # q(a|s), (B, J)
    joint = posterior.reshape((B,) + tuple(heads))
    loss, d_logits, kls, start = 0.0, np.zeros_like(logits_heads), np.zeros(len(heads)), 0
    for h, size in enumerate(heads):
        axes = tuple(1 + j for j in range(len(heads)) if j != h)
        marginal = joint.sum(axis=axes) if axes else joint              # q_h, (B, size)
        log_pi = log_softmax(logits_heads[:, start:start + size])
        log_pi_target = log_softmax(target_logits_heads[:, start:start + size])
        pi, pi_target = np.exp(log_pi), np.exp(log_pi_target)
        kls[h] = float(np.mean(np.sum(pi_target * (log_pi_target - log_pi), axis=1)))
        loss += -float(np.mean(np.sum(marginal * log_pi, axis=1))) + alpha[h] * kls[h]
        d_logits[:, start:start + size] = ((pi - marginal) + alpha[h] * (pi - pi_target)) / B
        start += size
    return loss, dual, d_dual, d_logits, kls


# SAC (Haarnoja et al., 2018, arXiv:1812.05905). Equation numbers are that paper's.
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0   # SAC's policy log std is clipped to [-20, 2]
                                        # (the authors' softlearning code and SB3's SAC)
LOG_2PI = math.log(2.0 * math.pi)


def squashed_gaussian_forward(mean, log_std, noise):
    """SAC's policy sample, reparameterised (eq. 8) and squashed (appendix C):
        u = mean + exp(log_std) * noise,  a = tanh(u),
        log pi(a|s) = sum_d [log N(u_d | mean_d, std_d) - log(1 - tanh(u_d)^2)]              (eq. 21)
    with log N(u | mean, std) = -noise^2 / 2 - log_std - log(2 pi) / 2, and the tanh correction written
    log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)): the same number, finite for every u (the plain form
    underflows to log 0 for |u| > ~9 in float32).

    Args:
        mean, log_std (B, A): the policy's outputs at s (log_std already clipped); noise (B, A), N(0, 1).
    Returns:
        (a (B, A) in [-1, 1], log pi(a|s) (B,), cache for squashed_gaussian_backward).
    """
    std = np.exp(log_std)
    u = mean + std * noise
    a = np.tanh(u)
    log_det = 2.0 * (math.log(2.0) - u - softplus(-2.0 * u))             # log(1 - tanh(u)^2)
    log_pi = np.sum(-0.5 * noise * noise - log_std - 0.5 * LOG_2PI - log_det, axis=-1)
    return a, log_pi, (a, std, noise)


def squashed_gaussian_backward(d_a, d_log_pi, cache):
    """Gradients of squashed_gaussian_forward's (a, log pi) with the noise held (the reparameterised
    gradient, eq. 10): with du/dmean = 1, du/dlog_std = std * noise, da/du = 1 - a^2, and
    d log pi / du = 2 a (d/du of -log(1 - tanh(u)^2)), d log pi / dlog_std = -1 directly:
        d_u = d_a (1 - a^2) + d_log_pi 2 a,  d_mean = d_u,  d_log_std = d_u std noise - d_log_pi.

    Args:
        d_a (B, A): dL/da; d_log_pi (B,): dL/dlog pi; cache: squashed_gaussian_forward's.
    Returns:
        (d_mean (B, A), d_log_std (B, A)).
    """
    a, std, noise = cache
    d_log_pi = d_log_pi[:, None]
    d_u = d_a * (1.0 - a * a) + d_log_pi * 2.0 * a
    return d_u, d_u * std * noise - d_log_pi


def soft_td_target(reward, discount, next_q1, next_q2, next_log_pi, alpha: float):
    """SAC's critic target, clipped double-Q (section 6: the minimum of the two target critics):
        y = r + d (min(Q1'(s', a'), Q2'(s', a')) - alpha log pi(a'|s')),  a' ~ pi(.|s')       (eq. 3, 5)
    the soft value of eq. 3 at one sampled a'. All (B,); alpha > 0, the temperature. Returns y (B,)."""
    return reward + discount * (np.minimum(next_q1, next_q2) - alpha * next_log_pi)


def sac_policy_loss(log_pi, q1, q2, alpha: float):
    """SAC's policy loss at a = tanh(mean + std eps), eps held (eq. 9), via the smaller critic (section 6):
        L = mean_b [alpha log pi(a_b|s_b) - min(Q1(s_b, a_b), Q2(s_b, a_b))].

    Args:
        log_pi, q1, q2 (B,); alpha > 0.
    Returns:
        (L, dL/dlog_pi (B,), dL/dq1 (B,), dL/dq2 (B,)): the min's gradient goes to the smaller critic of
        each row (to Q1 on a tie).
    """
    B = len(log_pi)
    first = q1 <= q2
    loss = float(np.mean(alpha * log_pi - np.where(first, q1, q2)))
    d_q1, d_q2 = -first.astype(q1.dtype) / B, -(~first).astype(q2.dtype) / B
    return loss, np.full(B, alpha / B, log_pi.dtype), d_q1, d_q2


def sac_temperature_loss(log_alpha: float, log_pi, target_entropy: float):
    """SAC's temperature loss (eq. 18, J(alpha) = E[-alpha log pi(a|s) - alpha H_target]), as the authors'
    softlearning code and SB3 take it, in log alpha:
        L = -mean_b log_alpha (log pi(a_b|s_b) + H_target),  log pi held,
    so alpha rises while the policy's entropy -log pi is below H_target (= -A, section 5) and falls while
    it is above. Returns (L, dL/dlog_alpha).
    """
    gap = float(np.mean(log_pi)) + target_entropy
    return -log_alpha * gap, -gap


# ---------------------------------------------------------------------------
# The learner
# ---------------------------------------------------------------------------
# LearnerConfig's numeric fields: (low, high, low end open); the high end is always closed. The upper bounds
# are typo guards where a value exhausts memory or breaks the arithmetic (one update builds arrays of
# batch x samples x atoms, the replay ring is replay_size x (2 O + A + 2) float32 numbers).
MAX_WIDTH = 4096            # units in a hidden layer, and observation entries (ours: 64; ACME's largest: 512)
MAX_ATOMS = 1001            # categorical critic atoms (C51 and ACME: 51)
MAX_SAMPLES = 1024          # MPO's sampled actions per state (ACME: 20; ours 16)
MAX_BATCH = 65_536          # transitions per update (ACME: 256)
MAX_REPLAY = 10_000_000     # transitions in replay (ACME: 1,000,000; 10^7 of our LLA's are ~2.2 GB)
MAX_SUPPORT = 1e6           # |v_min|, |v_max|: the support's ends (ACME: 150);
                            # our returns are scaled into +-150
MAX_N_STEP = 1000           # steps per n-step transition (ACME: 5)
MAX_PERIOD = 10**9          # learner steps between target-network copies (ACME: 100)
MAX_LAYERS = 32             # hidden layers of a network (ours: 2; ACME's deepest: 3)
MAX_JOINT_ACTIONS = 4096    # prod(heads) of a discrete policy: its critic outputs J x num_atoms values per
                            # state (hvac_hrl's largest HLA: 2^6 patterns x 48 goals = 3,072; a product of
                            # 3.5e12 ended in a MemoryError)
# Bounds found by probing the first updates of every preset (tests/test_api_bounds.py): larger values passed
# the config check and ended in NonFiniteError at update 1 or 2.
MAX_KL = 1000.0             # nats, the KL bounds epsilon*: (paper §5.2: 0.1 and 0.01); a bound of e^1000 in
                            # probability ratio never binds, and epsilon_mean = 1e50 overflowed the duals
MAX_DUAL_PARAM = 1e6        # |init_*_param|, the duals' softplus parameters (ACME's largest: 1000): a
                            # multiplier (~ its parameter) scales the KL's gradients; 1e30 overflowed float32
MAX_STD = 100.0             # init_scale, min_scale, sigma: a Gaussian std of actions in [-1, 1] (ours 0.5,
                            # 1e-6, 0.3): 100 already puts almost every sample at the clip; init_scale = 1e20
                            # overflowed
MAX_CLIP_NORM = 1e6         # the global gradient norm clipped at (ACME: 40): above it nothing is ever clipped
NUMBER_RANGES = {
    "obs_dim": (1, MAX_WIDTH, False), "gamma": (0.0, 1.0, False), "n_step": (1, MAX_N_STEP, False),
    "batch_size": (1, MAX_BATCH, False), "target_period": (1, MAX_PERIOD, False), "tau": (0.0, 1.0, True),
    "critic_lr": (0.0, 1.0, True), "policy_lr": (0.0, 1.0, True), "dual_lr": (0.0, 1.0, True),
    "clip_norm": (0.0, MAX_CLIP_NORM, True), "num_atoms": (2, MAX_ATOMS, False),
    "v_min": (-MAX_SUPPORT, MAX_SUPPORT, False), "v_max": (-MAX_SUPPORT, MAX_SUPPORT, False),
    "num_samples": (1, MAX_SAMPLES, False),
    "epsilon": (0.0, MAX_KL, True), "epsilon_mean": (0.0, MAX_KL, True),
    "epsilon_std": (0.0, MAX_KL, True), "epsilon_policy": (0.0, MAX_KL, True),
    "init_eta_param": (-MAX_DUAL_PARAM, MAX_DUAL_PARAM, False),
    "init_alpha_mean_param": (-MAX_DUAL_PARAM, MAX_DUAL_PARAM, False),
    "init_alpha_std_param": (-MAX_DUAL_PARAM, MAX_DUAL_PARAM, False), "init_scale": (0.0, MAX_STD, True),
    "min_scale": (0.0, MAX_STD, True), "sigma": (0.0, MAX_STD, False),
    "replay_size": (1, MAX_REPLAY, False), "min_replay": (0, MAX_REPLAY, False),
}
INTEGER_FIELDS = {"obs_dim", "n_step", "batch_size", "target_period", "num_atoms", "num_samples",
                  "replay_size", "min_replay"}
SET_BY_THE_CALLER = ("preset", "obs_dim", "action_dim")   # make_learner's own arguments, never overrides


@dataclass
class LearnerConfig:
    """Everything that defines a learner. Defaults are ACME's where they fit these machines.

    ``critic`` and ``policy`` are the two choices that make the presets differ.
    """

    # A name, named in messages and checkpoints: the PRESETS entry it was made from (make_learner accepts only
    # those), or any name for a config built by hand; what the learner does is the fields below, all of them
    # saved in its checkpoints, so a name outside PRESETS changes nothing.
    preset: str = "dmpo"
    obs_dim: int = 1
    action_dim: int | tuple[int, ...] = 1   # what the policy outputs. Continuous: an int, A, the action
                                      # vector's size (actions in [-1, 1]; the flat agents pass the env's 2n).
                                      # Discrete: an int, one head's number of actions, or a tuple of head
                                      # sizes (a product of categoricals; JSON's list is read back as one)
    critic: str = "categorical"       # "scalar" (DDPG, SAC) or "categorical" (D4PG, DMPO)
    policy: str = "mpo"               # "dpg" (DDPG, D4PG), "mpo" (DMPO) or "sac" (SAC: two scalar critics,
                                      # a tanh-squashed Gaussian, a learned temperature; ReLU networks
                                      # without layer norm, the SAC paper's, Haarnoja et al. 2018, Table 1)
    discrete: bool = False            # categorical policy over discrete actions (dmpo_discrete)
    gamma: float = 0.99               # ACME: the discount per step; the learner never reads it: who builds
                                      # transitions does (n_step_transitions' gamma), and observe's
                                      # discount is gamma^k (1 - terminal)
    n_step: int = 5                   # ACME: 5-step transitions for DDPG, D4PG and DMPO
    batch_size: int = 256             # ACME
    target_period: int = 100          # ACME (100): target networks copied every target_period learner steps
    tau: float = 1.0                  # each of those: target <- tau online + (1 - tau) target; 1: a copy
                                      # (ACME); SAC: 0.005 every step (Haarnoja et al. 2018, Table 1)
    critic_lr: float = 1e-4           # ACME: Adam 1e-4
    policy_lr: float = 1e-4           # ACME
    dual_lr: float = 1e-2             # ACME: MPO dual variables, Adam 1e-2; SAC: its log temperature
    clip_norm: float = 40.0           # ACME: gradients clipped by global norm 40
    num_atoms: int = 51               # ACME: 51 atoms (C51)
    v_min: float = -150.0             # ACME control-suite examples; callers scale rewards to fit
    v_max: float = 150.0
    critic_hidden: tuple = (64, 64)   # ours (ACME: 512, 512, 256), sized for bench.py's speed targets
    policy_hidden: tuple = (64, 64)   # ours (ACME: 256, 256, 256)
    num_samples: int = 16             # actions sampled per state for the E-step and the target (ACME: 20;
                                      # 16 keeps a DMPO update under 8 ms on 2 cores)
    epsilon: float = 0.1              # paper §5.2: KL bound of the E-step
    epsilon_mean: float = 0.01        # paper §5.2: KL bound on the Gaussian mean (per dimension)
    epsilon_std: float = 1e-6         # ACME: KL bound on the Gaussian std (per dimension)
    epsilon_policy: float = 0.01      # discrete MPO: KL bound per categorical head (= epsilon_mean)
    # The duals are softplus(param) + 1e-8 (positive_dual): these set the params, not the duals' logs.
    init_eta_param: float = 10.0           # ACME DMPO learner: MPO's dual eta starts at softplus(10) ~ 10
    init_alpha_mean_param: float = 10.0    # ACME: the mean's KL multipliers
    init_alpha_std_param: float = 10.0     # ours (ACME's DMPO learner: 1000, which holds the std at its
                                           # initial value for ~1e5 steps;
                                           # 10 lets it adapt within our budgets)
    init_scale: float = 0.5           # Gaussian head's initial std (ACME DMPO example: 0.7)
    min_scale: float = 1e-6           # ACME: std floor
    sigma: float = 0.3                # ACME DDPG/D4PG: Gaussian exploration noise
    replay_size: int = 1_000_000      # ACME max_replay_size (the ring is allocated lazily by the OS)
    min_replay: int = 1000            # ACME min_replay_size; at most replay_size
    dtype: str = "float32"            # float64 for gradient checks
    policy_on_terminal: bool = True   # ACME (every preset): the policy and dual losses use every sampled
                                      # next_obs. False leaves out those whose discount is 0: terminal or
                                      # horizon states, where the critic is never trained when they are
                                      # never a start state. The HLA (hvac_hrl.HLA_LEARNER, up to a third
                                      # of whose next states are horizon states) sets False
                                      # (docs/DEVIATIONS.md, deviation 12, has what that measured).
                                      # False needs non-terminal samples: on a one-step task (every
                                      # discount 0) no row qualifies, so update() skips the policy
                                      # step, warns once and counts it (policy_skipped).

    def __post_init__(self):
        if isinstance(self.action_dim, list):
            self.action_dim = tuple(self.action_dim)
        if isinstance(self.critic_hidden, list) or isinstance(self.policy_hidden, list):
            self.critic_hidden, self.policy_hidden = tuple(self.critic_hidden), tuple(self.policy_hidden)
        name = lambda field: f"LearnerConfig({self.preset}).{field}"
        checks.check(isinstance(self.preset, str) and bool(self.preset),
                     f"LearnerConfig.preset must be a non-empty string, got {self.preset!r}")
        for field, allowed in (("critic", ("scalar", "categorical")), ("policy", ("dpg", "mpo", "sac")),
                               ("dtype", ("float32", "float64"))):
            checks.check_choice(name(field), getattr(self, field), allowed)
        for field in ("discrete", "policy_on_terminal"):
            checks.check_bool(name(field), getattr(self, field))
        for field, (low, high, low_open) in NUMBER_RANGES.items():
            if field in INTEGER_FIELDS:
                checks.check_integer(name(field), getattr(self, field), low, high)
            else:
                checks.check_number(name(field), getattr(self, field), low, high, low_open)
            # JSON-able
            setattr(self, field, (int if field in INTEGER_FIELDS else float)(getattr(self, field)))
        # the critic needs a hidden layer: _critic_tiled splits its first layer into the observation's part
        # and the action's
        for field, least in (("critic_hidden", 1), ("policy_hidden", 0)):
            widths = getattr(self, field)
            checks.check(isinstance(widths, tuple) and least <= len(widths) <= MAX_LAYERS
                         and all(checks.is_integer(h) and 1 <= h <= MAX_WIDTH for h in widths),
                         f"{name(field)} must be a tuple of integer layer widths in 1..{MAX_WIDTH}, "
                         f"{least}..{MAX_LAYERS} of them, got {widths!r}")
            setattr(self, field, tuple(int(h) for h in widths))
        self.discrete, self.policy_on_terminal = bool(self.discrete), bool(self.policy_on_terminal)
        self._check_combinations(name)
        if isinstance(self.action_dim, tuple):
            self.action_dim = tuple(int(h) for h in self.action_dim)
        else:
            self.action_dim = int(self.action_dim)

    def _check_combinations(self, name):
        """The checks that relate two fields (``name(field)`` is the field as messages name it)."""
        heads = self.action_dim if isinstance(self.action_dim, tuple) else (self.action_dim,)
        checks.check(bool(heads) and all(checks.is_integer(h) and 1 <= h <= MAX_WIDTH for h in heads),
                     f"{name('action_dim')} must be an integer in 1..{MAX_WIDTH} (or, discrete, a tuple "
                     f"of integer head sizes in 1..{MAX_WIDTH}), got {self.action_dim!r}")
        checks.check(not self.discrete or math.prod(heads) <= MAX_JOINT_ACTIONS,
                     f"{name('action_dim')} must have a product of head sizes (joint actions, each a critic "
                     f"output) <= {MAX_JOINT_ACTIONS}, got {self.action_dim!r} ({math.prod(heads):,})")
        checks.check(not isinstance(self.action_dim, tuple) or self.discrete,
                     f"{name('action_dim')} must be an integer for continuous actions (a tuple of head sizes "
                     f"needs discrete=True), got {self.action_dim!r}")
        checks.check(not self.discrete or (self.policy, self.critic) == ("mpo", "categorical"),
                     f"{name('discrete')} must be False unless policy='mpo' and critic='categorical' "
                     f"(dmpo_discrete)")
        checks.check(self.policy != "sac" or self.critic == "scalar",
                     f"{name('critic')} must be 'scalar' for policy='sac' (its two critics are scalar)")
        checks.check(self.v_min < self.v_max,
                     f"{name('v_max')} must be > v_min = {self.v_min}, got {self.v_max!r}")
        checks.check(self.replay_size >= self.batch_size,
                     f"{name('replay_size')} must be >= batch_size = {self.batch_size}, "
                     f"got {self.replay_size!r}")
        # replay could never hold min_replay: no update, ever
        checks.check(self.min_replay <= self.replay_size,
                     f"{name('min_replay')} must be <= replay_size = {self.replay_size} "
                     f"(replay never holds more), got {self.min_replay!r}")

    @property
    def heads(self) -> tuple:
        """Action head sizes (discrete), or (A,) for continuous actions."""
        return tuple(self.action_dim) if isinstance(self.action_dim, tuple) else (int(self.action_dim),)


PRESETS = {
    "ddpg": dict(critic="scalar", policy="dpg"),                          # Lillicrap et al. (2016)
    "d4pg": dict(critic="categorical", policy="dpg"),                     # Barth-Maron et al. (2018)
    "dmpo": dict(critic="categorical", policy="mpo"),                     # Hoffman et al. (2020), ACME
    "dmpo_discrete": dict(critic="categorical", policy="mpo", discrete=True),  # MPO, exact E-step (above)
    # Haarnoja et al. (2018, arXiv:1812.05905), Table 1: Adam 3e-4 for every loss, 1-step targets, Polyak
    # tau 0.005 every step. The sizes (64 x 64), replay and clipping are the other presets' (LearnerConfig).
    "sac": dict(critic="scalar", policy="sac", n_step=1, critic_lr=3e-4, policy_lr=3e-4, dual_lr=3e-4,
                target_period=1, tau=0.005),
}


class Learner:
    """An off-policy actor-critic learner with a target critic and a target policy.

    Use ``make_learner`` to build one from a preset. Public surface:
        act(obs_batch, explore)       -> (B, A) in [-1, 1], or integer actions (discrete)
        observe(obs, action, reward, discount, next_obs)   adds a batch of transitions
        update()                      -> dict of losses and duals, one learner step
        save(path) / load_learner(path)
    and the parts a reader studies: gaussian_head (the DMPO policy's mean and std), joint_log_prior
    (the HLA's product of heads), critic_loss, dpg_loss, mpo_loss, discrete_critic_loss, discrete_mpo_loss,
    and SAC's sac_head, sac_critic_losses, sac_policy_losses.

    Networks: ``critic``, ``policy`` and their targets; SAC has a second critic (``critic2``) and a target of
    each critic, but no target policy (its targets sample the current policy, eq. 3).
    """

    def __init__(self, config: LearnerConfig, seed: int = 0):
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"{config.preset}: seed must be an integer >= 0, got {seed!r}")
        self.config = cfg = config
        self.rng = np.random.default_rng(seed)
        self.dtype = dtype = np.dtype(cfg.dtype).type
        O, heads = int(cfg.obs_dim), cfg.heads
        self.obs_dim, self.heads = O, heads             # heads: (A,) continuous, the head sizes discrete
        self.num_joint = int(np.prod(heads))
        K = cfg.num_atoms if cfg.critic == "categorical" else 1
        self.atoms = np.linspace(cfg.v_min, cfg.v_max, cfg.num_atoms).astype(dtype)
        rng = self.rng
        if cfg.discrete:
            # every joint action's value distribution in one pass: (B, O) -> (B, J * K)
            critic_sizes = (O,) + cfg.critic_hidden + (self.num_joint * K,)
            policy_sizes = (O,) + cfg.policy_hidden + (sum(heads),)
            self.action_size = len(heads)               # entries of one action in replay: one per head
        else:
            self.action_size = A = heads[0]             # entries of one action: A
            critic_sizes = (O + A,) + cfg.critic_hidden + (K,)
            policy_sizes = (O,) + cfg.policy_hidden + (A if cfg.policy == "dpg" else 2 * A,)
        self._build_networks(critic_sizes, policy_sizes, rng)
        sac = cfg.policy == "sac"
        # MPO's dual variables: unconstrained params, each dual = positive_dual(param) (softplus, as ACME)
        self.duals = {}
        if cfg.policy == "mpo":
            self.duals["eta_param"] = np.full(1, cfg.init_eta_param)
            if cfg.discrete:
                self.duals["alpha_param"] = np.full(len(heads), cfg.init_alpha_mean_param)
            else:
                self.duals["alpha_mean_param"] = np.full(self.action_size, cfg.init_alpha_mean_param)
                self.duals["alpha_std_param"] = np.full(self.action_size, cfg.init_alpha_std_param)
        if sac:   # SAC's temperature alpha = exp(log_alpha), from 1 (SB3's ent_coef="auto" starts there)
            self.duals["log_alpha"] = np.zeros(1)
        self.duals = FlatViews(self.duals)               # views of self.duals.flat: write them in place
        self.dual_opt = Adam(self.duals, cfg.dual_lr)
        action_shape, action_dtype = (((len(heads),), np.int64) if cfg.discrete
                                      else ((self.action_size,), dtype))
        self.replay = ReplayBuffer(cfg.replay_size, O, action_shape, action_dtype, dtype)
        self.steps = 0
        # updates without a policy step (see _report_policy_skip)
        self.policy_skips = 0
        self._gauss_scale = cfg.init_scale / math.log(2.0)   # std = softplus(raw) * init / softplus(0) + min

    def _build_networks(self, critic_sizes: tuple, policy_sizes: tuple, rng: np.random.Generator):
        """The networks, their targets (copies of them) and their optimizers; the weights are drawn from
        ``rng`` in this order. SAC's (policy 'sac'): the SAC paper's ReLU networks without layer norm
        (Table 1), a second critic (twin critics, section 6) and a target of each critic, no target policy."""
        cfg, sac = self.config, self.config.policy == "sac"
        net = dict(dtype=self.dtype, layer_norm=False, activation="relu") if sac else dict(dtype=self.dtype)
        self.critic = MLP(critic_sizes, rng, final_scale=0.1, **net)
        self.policy = MLP(policy_sizes, rng, final_scale=0.1, **net)
        self.critic_target = MLP(critic_sizes, rng, **net)
        if sac:
            self.critic2 = MLP(critic_sizes, rng, final_scale=0.1, **net)
            self.critic2_target = MLP(critic_sizes, rng, **net)
            self.targets = (("critic", "critic_target"), ("critic2", "critic2_target"))
        else:
            self.policy_target = MLP(policy_sizes, rng, **net)
            self.targets = (("critic", "critic_target"), ("policy", "policy_target"))
        for online, target in self.targets:
            getattr(self, target).copy_from(getattr(self, online))
        # every network and optimizer, in the order checkpoints hold them
        self.networks = ("critic", "policy") + tuple(target for _, target in self.targets)
        self.critic_opt = Adam(self.critic.params, cfg.critic_lr)
        self.policy_opt = Adam(self.policy.params, cfg.policy_lr)
        self.optimizers = ("critic_opt", "policy_opt", "dual_opt")
        if sac:
            self.networks += ("critic2",)
            self.critic2_opt = Adam(self.critic2.params, cfg.critic_lr)
            self.optimizers += ("critic2_opt",)

    # -- acting ------------------------------------------------------------------
    def gaussian_head(self, raw):
        """Gaussian head: mean = raw[:, :A],
        std = softplus(raw[:, A:]) * init_scale / softplus(0) + min_scale."""
        A = self.action_size
        return raw[..., :A], softplus(raw[..., A:]) * self._gauss_scale + self.config.min_scale

    def sac_head(self, raw):
        """SAC's head: the pre-tanh Gaussian's mean = raw[:, :A], log std = clip(raw[:, A:], -20, 2)."""
        A = self.action_size
        return raw[..., :A], np.clip(raw[..., A:], LOG_STD_MIN, LOG_STD_MAX)

    def _obs(self, obs):
        obs = np.asarray(obs, dtype=self.dtype)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"{self.config.preset}: observations must have shape (B, {self.obs_dim}), "
                             f"got {obs.shape}")
        if not np.isfinite(obs).all():
            raise ValueError(f"{self.config.preset}: observations must be finite")
        return obs

    def act(self, obs, explore: bool) -> np.ndarray:
        """Actions for a batch of observations (B, O).

        Continuous: (B, A) in [-1, 1]; with ``explore`` DPG adds N(0, sigma) noise, MPO samples its
        Gaussian and SAC its squashed Gaussian; without, DPG returns mu(s), MPO its mean (clipped) and SAC
        tanh(mean). Discrete: integer actions,
        (B,) for one head or (B, H) for several; sampled from pi with ``explore``, its mode without.
        """
        if not isinstance(explore, (bool, np.bool_)):
            raise ValueError(f"{self.config.preset}: explore must be True or False, got {explore!r}")
        obs, cfg = self._obs(obs), self.config
        raw = self.policy(obs)
        if cfg.discrete:
            actions, start = [], 0
            for size in self.heads:
                logits = raw[:, start:start + size]
                if explore:
                    p = np.exp(log_softmax(logits.astype(np.float64)))
                    u = self.rng.random((len(obs), 1))
                    actions.append(np.minimum((p.cumsum(axis=1) < u).sum(axis=1), size - 1))
                else:
                    actions.append(np.argmax(logits, axis=1))
                start += size
            out = np.stack(actions, axis=1)
            return out[:, 0] if isinstance(cfg.action_dim, (int, np.integer)) else out
        if cfg.policy == "dpg":
            action = np.tanh(raw)
            if explore:
                action = action + cfg.sigma * self.rng.standard_normal(action.shape, dtype=self.dtype)
        elif cfg.policy == "sac":
            mean, log_std = self.sac_head(raw)
            if explore:
                mean = mean + np.exp(log_std) * self.rng.standard_normal(mean.shape, dtype=self.dtype)
            action = np.tanh(mean)
        else:
            mean, std = self.gaussian_head(raw)
            action = mean + std * self.rng.standard_normal(mean.shape, dtype=self.dtype) if explore else mean
        return np.clip(action, -1.0, 1.0)

    def q_values(self, obs) -> np.ndarray:
        """A discrete learner's view of its choices: the online critic's expected value of every joint action,
        (B, O) -> (B, J) (joint actions in np.ravel_multi_index order of the heads), in the critic's units."""
        if not self.config.discrete:
            raise ValueError(f"{self.config.preset}: q_values is for discrete learners (dmpo_discrete)")
        obs = self._obs(obs)
        return softmax(self.critic(obs).reshape(len(obs), self.num_joint, -1)) @ self.atoms

    # -- storing -------------------------------------------------------------------
    def observe(self, obs, action, reward, discount, next_obs):
        """Add a batch of B transitions to replay.

        Args:
            obs: (B, O) finite observations s.
            action: continuous: (B, A) in [-1, 1] (what ``act`` returns; (B,) too when A = 1). Discrete:
                (B, H) integers, head h's in 0..heads[h] - 1 ((B,) too for one head). Nothing is reshaped
                or rounded: another shape, a value outside the range or a non-integer raises ValueError.
            reward: (B,) finite r (the discounted sum of a k-step transition's rewards).
            discount: (B,) gamma^k (1 - terminal), in [0, 1].
            next_obs: (B, O) the real next observation s', also at a terminal transition (discount 0):
                the policy and dual losses are evaluated at next_obs (as in ACME), so a placeholder
                there (zeros, say) trains the policy on states that never occur; with zeros every
                continuous preset learns worse. ``policy_on_terminal=False`` (the HLA) leaves such rows
                out of the policy loss; they are still stored with their real next_obs.
        """
        transitions = self._checked_transitions(obs, action, reward, discount, next_obs)
        try:
            self.replay.add(*transitions)
        except ValueError as error:
            raise ValueError(f"{self.config.preset}: {error}") from None

    def _checked_transitions(self, obs, action, reward, discount, next_obs) -> tuple:
        """``observe``'s arguments as replay stores them, (obs, action, reward, discount, next_obs): arrays of
        the learner's dtype (a discrete learner's actions int64, (B, H)), each checked as ``observe`` says;
        a ValueError naming the learner's preset otherwise (replay checks the discounts' range itself)."""
        who = self.config.preset
        obs, next_obs = self._obs(obs), self._obs(next_obs)
        reward = np.asarray(reward, dtype=self.dtype).reshape(-1)
        discount = np.asarray(discount, dtype=self.dtype).reshape(-1)
        action = np.asarray(action)
        width = len(self.heads) if self.config.discrete else self.action_size
        if not (action.shape == (len(obs), width) or (width == 1 and action.shape == (len(obs),))):
            raise ValueError(f"{who}: action must have shape ({len(obs)}, {width}) "
                             f"for {len(obs)} observations"
                             f"{f' (or ({len(obs)},))' if width == 1 else ''}, got {action.shape}")
        if action.dtype.kind not in "iuf":
            raise ValueError(f"{who}: action must be real numbers, got dtype {action.dtype}")
        if not np.isfinite(action).all():
            raise ValueError(f"{who}: rewards, discounts and actions must be finite")
        if self.config.discrete:
            if action.dtype.kind == "f" and not (action == np.round(action)).all():
                raise ValueError(f"{who}: discrete actions must be integers (in 0..head size - 1 "
                                 f"{self.heads}), got {action[action != np.round(action)][:3].tolist()}")
            action = action.reshape(len(obs), width).astype(np.int64)
            if (action < 0).any() or (action >= np.array(self.heads)).any():
                raise ValueError(f"{who}: discrete actions must be in 0..head size - 1 {self.heads}")
        else:
            if not (np.abs(action) <= 1.0).all():
                raise ValueError(f"{who}: continuous actions must be in [-1, 1] (act's range), got "
                                 f"{action[np.abs(action) > 1.0][:3].tolist()}")
            action = action.astype(self.dtype).reshape(len(obs), width)
        if not (len(reward) == len(discount) == len(obs) == len(next_obs)):
            raise ValueError(f"{who}: obs, action, reward, discount, next_obs need the same batch size")
        if not (np.isfinite(reward).all() and np.isfinite(discount).all()):
            raise ValueError(f"{who}: rewards, discounts and actions must be finite")
        return obs, action, reward, discount, next_obs

    @property
    def can_update(self) -> bool:
        """True once replay holds max(batch_size, min_replay) transitions."""
        return self.replay.size >= max(self.config.batch_size, self.config.min_replay)

    # -- learning --------------------------------------------------------------------
    def update(self) -> dict:
        """One learner step: critic, policy and duals, each with its own Adam; returns the losses and duals.

        The target networks move toward the online ones (``MLP.average_from``, by ``tau``; a copy at tau = 1)
        before every ``target_period``-th step. SAC steps its second critic too.
        ``policy_skipped`` is 1.0 when this step had no policy step (``policy_on_terminal`` False and every
        sampled transition terminal; the first one also warns), ``policy_skipped_total`` counts them.
        """
        cfg = self.config
        if not self.can_update:
            raise RuntimeError(f"{cfg.preset}: update() needs {max(cfg.batch_size, cfg.min_replay)} "
                               f"transitions in replay, has {self.replay.size}")
        if self.steps % cfg.target_period == 0:
            for online, target in self.targets:
                getattr(self, target).average_from(getattr(self, online), cfg.tau)
        self.steps += 1
        batch = self.replay.sample(self.rng, cfg.batch_size)
        critic2_grads = None
        if cfg.discrete:
            stats, critic_grads, policy_grads, dual_grads = self._losses_discrete(*batch)
        elif cfg.policy == "sac":
            stats, critic_grads, critic2_grads, policy_grads, dual_grads = self._losses_sac(*batch)
        else:
            stats, critic_grads, policy_grads, dual_grads = self._losses_continuous(*batch)
        self._check_finite(stats)
        critic_grads, stats["critic_grad_norm"] = clip_by_global_norm(
            flatten_like(critic_grads, self.critic.params), cfg.clip_norm)
        if critic2_grads is not None:                    # SAC's second critic, clipped on its own
            critic2_grads, stats["critic2_grad_norm"] = clip_by_global_norm(
                flatten_like(critic2_grads, self.critic2.params), cfg.clip_norm)
            self._check_finite({"critic2_grad_norm": stats["critic2_grad_norm"]})
        # no policy step when no row of the batch is kept (_policy_rows)
        policy_step = bool(policy_grads)
        if not policy_step:
            self._report_policy_skip()
        stats["policy_skipped"], stats["policy_skipped_total"] = (float(not policy_step),
                                                                  float(self.policy_skips))
        stats["policy_grad_norm"] = 0.0
        if policy_step:
            policy_grads, stats["policy_grad_norm"] = clip_by_global_norm(
                flatten_like(policy_grads, self.policy.params), cfg.clip_norm)
        self._check_finite({"critic_grad_norm": stats["critic_grad_norm"],
                            "policy_grad_norm": stats["policy_grad_norm"]})
        self.critic_opt.step(self.critic.flat, critic_grads)
        if critic2_grads is not None:
            self.critic2_opt.step(self.critic2.flat, critic2_grads)
        if policy_step:
            self.policy_opt.step(self.policy.flat, policy_grads)
        if dual_grads:
            self.dual_opt.step(self.duals.flat, flatten_like(dual_grads, self.duals))
            if cfg.policy == "mpo":          # MPO's softplus parameters are floored (SAC's log alpha is free)
                np.maximum(self.duals.flat, DUAL_PARAM_FLOOR, out=self.duals.flat)
        self._check_parameters()
        return stats

    def _report_policy_skip(self):
        """Count an update without a policy step; warn the first time (a learner never skips silently)."""
        self.policy_skips += 1
        if self.policy_skips == 1:
            warnings.warn(f"learner '{self.config.preset}': update {self.steps} skipped its policy step: "
                          f"policy_on_terminal=False and every sampled transition is terminal (discount 0), "
                          f"so no row qualifies for the policy loss; the policy does not learn from such "
                          f"batches (update() reports policy_skipped; this warning is given once)",
                          RuntimeWarning, stacklevel=3)

    def _check_finite(self, values: dict):
        for name, value in values.items():
            if not math.isfinite(value):
                raise NonFiniteError(f"learner '{self.config.preset}': {name} is {value} "
                                     f"at learner step {self.steps}")

    def _check_parameters(self):
        """Every parameter finite: one sum per flat buffer; a non-finite one is named (the first found)."""
        online = (("critic", self.critic.params), ("policy", self.policy.params), ("dual", self.duals))
        if self.config.policy == "sac":
            online += (("critic2", self.critic2.params),)
        for prefix, views in online:
            if not math.isfinite(float(np.sum(views.flat))):
                name, value = next((k, v) for k, v in views.items() if not np.isfinite(v).all())
                raise NonFiniteError(f"learner '{self.config.preset}': parameter {prefix}.{name} is "
                                     f"{float(np.sum(value))} at learner step {self.steps}")

    # speed: plain form net.forward(concat(obs broadcast to (N, B, O), actions))[0];
    # tests/test_agents_grad.py::test_infer_and_the_tiled_critic_give_forwards_numbers checks they agree
    def _critic_tiled(self, net: MLP, obs, actions):
        """Critic outputs for N actions per state, (N, B, K), without caches (the target critic).

        The first layer's observation part is computed once per state. When layer norm follows, its
        centring is linear, h - mean_j(h) = x (W - mean_j W) + (b - mean_j b), so it is folded into
        the (small) first-layer weights instead of being applied to all N * B rows.
        """
        O, (N, B, _) = self.obs_dim, actions.shape
        W, b = net.params["W0"], net.params["b0"]
        centred = net.ops[1][0] == "layernorm"
        if centred:
            W, b = W - _mean_last(W), b - b.mean()
        first = np.add((obs @ W[:O] + b)[None], actions @ W[O:]).reshape(N * B, -1)   # 2-D matmuls are faster
        return net.infer(first, start=1, centred=centred).reshape(N, B, -1)

    def _expected(self, logits):
        """(Q, probabilities) of a critic output: (the scalar itself, None) for a scalar critic, or
        (sum_k p_k z_k, p = softmax(logits)) for a categorical one; the DPG loss differentiates Q."""
        if self.config.critic == "scalar":
            return logits[..., 0], None
        probs = softmax_last(logits)
        return probs @ self.atoms, probs

    def _losses_continuous(self, obs, action, reward, discount, next_obs):
        cfg = self.config
        # TARGET: the value of next_obs under the target policy (one action for DPG, N samples for MPO)
        target_raw = self.policy_target(next_obs)
        if cfg.policy == "dpg":
            next_actions = np.tanh(target_raw)[None]                                  # (1, B, A)
        else:
            target_mean, target_std = self.gaussian_head(target_raw)
            noise = standard_normal(self.rng, (cfg.num_samples,) + target_mean.shape, self.dtype)
            next_actions = target_mean + target_std * noise                          # (N, B, A)
        next_out = self._critic_tiled(self.critic_target, next_obs,
                                      np.clip(next_actions, -1.0, 1.0))                 # (N, B, K)
        if cfg.critic == "scalar":
            next_q = next_out[..., 0]                                                 # (N, B)
            target = reward + discount * next_q.mean(axis=0)                          # y = r + d Q'(s', a')
        else:                                        # Z(s') = the mean of the N samples' distributions
            N, B = next_out.shape[:2]
            q, mixture = categorical_mixture(next_out.transpose(1, 0, 2),
                                             np.full((B, N), 1.0 / N, self.dtype), self.atoms)
            next_q = q.T                                                              # (N, B)
            target = categorical_projection(self.atoms, mixture, reward, discount)
        # CRITIC, then POLICY at next_obs as ACME (the target critic's values serve both losses)
        critic_loss, critic_grads = self.critic_loss(obs, action, target)
        stats = {"critic_loss": critic_loss, "q_mean": float(np.mean(next_q))}
        keep = self._policy_rows(discount)
        if keep is None:
            return stats, critic_grads, {}, {}
        if cfg.policy == "dpg":
            stats["policy_loss"], policy_grads = self.dpg_loss(next_obs[keep])
            return stats, critic_grads, policy_grads, {}
        policy_stats, policy_grads, dual_grads = self.mpo_loss(
            next_obs[keep], next_actions[:, keep], next_q[:, keep], target_mean[keep], target_std[keep])
        stats.update(policy_stats)
        return stats, critic_grads, policy_grads, dual_grads

    def _policy_rows(self, discount):
        """The batch rows the policy and dual losses use: all (``policy_on_terminal``), or those whose
        next_obs is not terminal (discount > 0); None if that leaves none (no policy step then)."""
        if self.config.policy_on_terminal:
            return slice(None)
        keep = discount > 0
        return keep if keep.any() else None

    def critic_loss(self, obs, action, target, critic: MLP | None = None):
        """Critic loss at (obs, action) toward ``target`` (scalar y (B,) or projected probs (B, K)) of
        ``critic`` (default the critic; SAC's second critic is the other).

        Returns (loss, gradients of the critic's parameters).
        """
        critic = self.critic if critic is None else critic
        out, cache = critic.forward(np.concatenate([obs, action], axis=1))
        if self.config.critic == "scalar":
            loss, d_q = td_loss(out[:, 0], target)
            d_out = d_q[:, None]
        else:
            loss, d_out = categorical_cross_entropy(out, target)
        return loss, critic.backward(d_out.astype(self.dtype), cache)[1]

    def _losses_sac(self, obs, action, reward, discount, next_obs):
        """One SAC step's losses, all from the networks before the step (as the authors' softlearning
        code computes them): the two critics' at obs toward the soft target from next_obs; the policy's
        and the temperature's at obs, the states of replay (eq. 9; DPG and MPO here use next_obs, as ACME).
        Returns (stats, critic grads, critic2 grads, policy grads, dual grads)."""
        noise = standard_normal(self.rng, (2,) + action.shape, self.dtype)      # eps at s', then at s
        stats, critic_grads, critic2_grads = self.sac_critic_losses(obs, action, reward, discount, next_obs,
                                                                   noise[0])
        keep = self._policy_rows(discount)
        if keep is None:
            return stats, critic_grads, critic2_grads, {}, {}
        policy_stats, policy_grads, dual_grads = self.sac_policy_losses(obs[keep], noise[1][keep])
        stats.update(policy_stats)
        return stats, critic_grads, critic2_grads, policy_grads, dual_grads

    def sac_critic_losses(self, obs, action, reward, discount, next_obs, next_noise):
        """SAC's critics (eq. 5): L_i = mean_b 0.5 (Q_i(s, a) - y)^2 for i = 1, 2, y the soft target with
        the clipped double-Q from a' = tanh(mean + std eps) ~ pi(.|s') (soft_td_target).

        Args:
            obs, next_obs (B, O); action (B, A); reward, discount (B,); next_noise (B, A) the eps of a'.
        Returns (stats, gradients of critic, gradients of critic2).
        """
        alpha = math.exp(float(self.duals["log_alpha"][0]))
        mean, log_std = self.sac_head(self.policy(next_obs))
        next_action, next_log_pi, _ = squashed_gaussian_forward(mean, log_std, next_noise)
        next_in = np.concatenate([next_obs, next_action], axis=1)
        next_q1, next_q2 = self.critic_target(next_in)[:, 0], self.critic2_target(next_in)[:, 0]
        target = soft_td_target(reward, discount, next_q1, next_q2, next_log_pi, alpha)
        loss1, grads1 = self.critic_loss(obs, action, target)
        loss2, grads2 = self.critic_loss(obs, action, target, self.critic2)
        return ({"critic_loss": loss1 + loss2, "q_mean": float(np.mean(np.minimum(next_q1, next_q2)))},
                grads1, grads2)

    def sac_policy_losses(self, obs, noise):
        """SAC's policy (eq. 9, through both online critics held fixed) and temperature (eq. 18) at ``obs``,
        a = tanh(mean + std eps) with eps = ``noise`` (B, A). Returns (stats, policy grads, dual grads)."""
        O, A = self.obs_dim, self.action_size
        log_alpha = float(self.duals["log_alpha"][0])
        alpha = math.exp(log_alpha)
        raw, cache = self.policy.forward(obs)
        mean, log_std = self.sac_head(raw)
        action, log_pi, sample_cache = squashed_gaussian_forward(mean, log_std, noise)
        x = np.concatenate([obs, action], axis=1)
        q1_out, q1_cache = self.critic.forward(x)
        q2_out, q2_cache = self.critic2.forward(x)
        policy_loss, d_log_pi, d_q1, d_q2 = sac_policy_loss(log_pi, q1_out[:, 0], q2_out[:, 0], alpha)
        d_action = (self.critic.backward(d_q1[:, None], q1_cache, param_grads=False)[0][:, O:]
                    + self.critic2.backward(d_q2[:, None], q2_cache, param_grads=False)[0][:, O:])
        d_mean, d_log_std = squashed_gaussian_backward(d_action, d_log_pi, sample_cache)
        d_log_std *= (raw[:, A:] > LOG_STD_MIN) & (raw[:, A:] < LOG_STD_MAX)    # the clip's gradient
        d_raw = np.concatenate([d_mean, d_log_std], axis=1).astype(self.dtype)
        temperature_loss, d_log_alpha = sac_temperature_loss(log_alpha, log_pi, -float(A))
        stats = {"policy_loss": policy_loss, "temperature_loss": temperature_loss, "temperature": alpha,
                 "entropy": -float(np.mean(log_pi)), "std_mean": float(np.mean(np.exp(log_std)))}
        return stats, self.policy.backward(d_raw, cache)[1], {"log_alpha": np.array([d_log_alpha])}

    def dpg_loss(self, obs):
        """DPG through the online critic: L = -mean_b Q(s, mu(s)), mu(s) = tanh(policy(s)).

        The critic is held fixed; dL/da flows back through it into the policy.
        Returns (loss, gradients of the policy's parameters).
        """
        raw, policy_cache = self.policy.forward(obs)
        pi = np.tanh(raw)
        q_out, q_cache = self.critic.forward(np.concatenate([obs, pi], axis=1))
        q_pi, probs = self._expected(q_out)
        d_q = dpg_action_gradient(np.ones_like(q_pi), len(q_pi))                     # dL/dQ per sample
        # dQ/dlogits of sum_k softmax(logits)_k z_k is p_k (z_k - Q)
        d_q_out = d_q[:, None] if probs is None else d_q[:, None] * probs * (self.atoms - q_pi[:, None])
        d_pi = self.critic.backward(d_q_out.astype(self.dtype), q_cache,
                                    param_grads=False)[0][:, self.obs_dim:]
        return -float(np.mean(q_pi)), self.policy.backward(d_pi * (1.0 - pi * pi), policy_cache)[1]

    def mpo_loss(self, obs, sampled_actions, q, target_mean, target_std):
        """Gaussian MPO at ``obs``: E-step weights from Q of the sampled actions, M-step, dual losses.

        Args:
            sampled_actions (N, B, A) from the target policy (unclipped), q (N, B) their values,
            target_mean, target_std (B, A) the target policy at obs.
        Returns (stats, policy gradients, dual gradients (of the softplus parameters)).
        """
        cfg, A = self.config, self.action_size
        duals = self.duals
        eta = float(positive_dual(duals["eta_param"][0]))
        alpha_mean, alpha_std = (positive_dual(duals["alpha_mean_param"]),
                                 positive_dual(duals["alpha_std_param"]))
        weights, eta_loss, d_eta = mpo_e_step(q, eta, cfg.epsilon)
        raw, cache = self.policy.forward(obs)
        mean, std = self.gaussian_head(raw)
        policy_loss, d_mean, d_std, kl_mean, kl_std = gaussian_mpo_loss(
            sampled_actions, weights, mean, std, target_mean, target_std, alpha_mean, alpha_std)
        d_raw = np.concatenate([d_mean, d_std * sigmoid(raw[:, A:]) * self._gauss_scale], axis=1)
        loss_alpha_mean, d_alpha_mean = kl_dual(alpha_mean, cfg.epsilon_mean, kl_mean)
        loss_alpha_std, d_alpha_std = kl_dual(alpha_std, cfg.epsilon_std, kl_std)
        dual_grads = {"eta_param": np.array([d_eta * sigmoid(duals["eta_param"][0])]),
                      "alpha_mean_param": d_alpha_mean * sigmoid(duals["alpha_mean_param"]),
                      "alpha_std_param": d_alpha_std * sigmoid(duals["alpha_std_param"])}
        stats = {"policy_loss": policy_loss, "eta_loss": eta_loss,
                 "alpha_loss": loss_alpha_mean + loss_alpha_std, "eta": eta,
                 "alpha_mean": float(np.mean(alpha_mean)), "alpha_std": float(np.mean(alpha_std)),
                 "kl_mean_rel": float(np.mean(kl_mean)) / cfg.epsilon_mean,
                 "kl_std_rel": float(np.mean(kl_std)) / cfg.epsilon_std, "std_mean": float(np.mean(std))}
        return stats, self.policy.backward(d_raw.astype(self.dtype), cache)[1], dual_grads

    def joint_log_prior(self, logits):
        """log pi(a) of every joint action of a product of categorical heads: (B, sum heads) -> (B, J)."""
        B, start, joint = len(logits), 0, np.zeros((len(logits), 1), logits.dtype)
        for size in self.heads:
            log_pi = log_softmax(logits[:, start:start + size])
            joint = (joint[:, :, None] + log_pi[:, None, :]).reshape(B, -1)
            start += size
        return joint

    def _losses_discrete(self, obs, action, reward, discount, next_obs):
        B, J, K = len(obs), self.num_joint, self.config.num_atoms
        # TARGET: Z(s', .) of every action, mixed by the target policy
        target_logits = self.policy_target(next_obs)
        log_prior = self.joint_log_prior(target_logits)                            # (B, J)
        next_q, mixture = categorical_mixture(self.critic_target(next_obs).reshape(B, J, K),
                                              np.exp(log_prior), self.atoms)     # (B, J), (B, K)
        target = categorical_projection(self.atoms, mixture, reward, discount)
        # CRITIC: cross-entropy on the taken joint action's row
        critic_loss, critic_grads = self.discrete_critic_loss(obs, action, target)
        # POLICY: exact E-step over all joint actions, M-step with a KL bound per head
        keep = self._policy_rows(discount)
        if keep is None:
            return {"critic_loss": critic_loss, "q_mean": float(np.mean(next_q))}, critic_grads, {}, {}
        stats, policy_grads, dual_grads = self.discrete_mpo_loss(next_obs[keep], log_prior[keep],
                                                                 next_q[keep], target_logits[keep])
        stats.update(critic_loss=critic_loss, q_mean=float(np.mean(next_q)))
        return stats, critic_grads, policy_grads, dual_grads

    def discrete_critic_loss(self, obs, action, target):
        """Cross-entropy of the taken joint action's value distribution; (loss, critic gradients).

        Only the taken action's K logits enter the loss, so the head (H, J * K) is applied, and
        differentiated, for those columns only: one small product per joint action in the batch.
        """
        B, J, K = len(obs), self.num_joint, self.config.num_atoms
        hidden, cache = self.critic.forward(obs, stop=-1)                          # (B, H)
        last = len(self.critic.sizes) - 2
        W = self.critic.params[f"W{last}"].reshape(-1, J, K)                      # (H, J, K)
        b = self.critic.params[f"b{last}"].reshape(J, K)
        joint_action = np.ravel_multi_index(tuple(action.T), self.heads)
        # speed: plain form the whole head's (B, J, K) logits, then the taken action's row of each;
        # tests/test_agents.py::test_speed_paths_equal_their_plain_forms checks they agree
        order = np.argsort(joint_action, kind="stable")
        # rows of each joint action
        groups = np.split(order, np.flatnonzero(np.diff(joint_action[order])) + 1)
        logits = np.empty((B, K), self.dtype)
        for rows in groups:
            logits[rows] = linear_forward(hidden[rows], W[:, joint_action[rows[0]]],
                                          b[joint_action[rows[0]]])[0]
        loss, d_logits = categorical_cross_entropy(logits, target)
        d_logits = d_logits.astype(self.dtype)
        dW, db, d_hidden = np.zeros_like(W), np.zeros_like(b), np.empty_like(hidden)
        for rows in groups:
            j = joint_action[rows[0]]
            d_hidden[rows], dW[:, j], db[j] = linear_backward(d_logits[rows], hidden[rows], W[:, j])
        grads = self.critic.backward(d_hidden, cache, stop=-1)[1]
        grads[f"W{last}"], grads[f"b{last}"] = dW.reshape(-1, J * K), db.reshape(-1)
        return loss, grads

    def discrete_mpo_loss(self, obs, log_prior, q, target_logits):
        """Categorical MPO at ``obs`` given pi_target's joint log-probabilities
        and Q of every joint action."""
        cfg, duals = self.config, self.duals
        eta = float(positive_dual(duals["eta_param"][0]))
        alpha = positive_dual(duals["alpha_param"])
        raw, cache = self.policy.forward(obs)
        policy_loss, eta_loss, d_eta, d_raw, kls = categorical_mpo_loss(
            log_prior, q, raw, target_logits, self.heads, eta, cfg.epsilon, alpha, cfg.epsilon_policy)
        alpha_loss, d_alpha = kl_dual(alpha, cfg.epsilon_policy, kls)
        dual_grads = {"eta_param": np.array([d_eta * sigmoid(duals["eta_param"][0])]),
                      "alpha_param": d_alpha * sigmoid(duals["alpha_param"])}
        stats = {"policy_loss": policy_loss, "eta_loss": eta_loss, "alpha_loss": alpha_loss,
                 "eta": eta, "alpha": float(np.mean(alpha)),
                 "kl_rel": float(np.mean(kls)) / cfg.epsilon_policy}
        return stats, self.policy.backward(d_raw.astype(self.dtype), cache)[1], dual_grads

    # -- checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Parameters, targets, optimizer states, duals, step, RNG state and config, as arrays."""
        state = {"config": np.array(json.dumps(dataclasses.asdict(self.config))),
                 "format_version": np.array(CHECKPOINT_VERSION),
                 "steps": np.array(self.steps),
                 "rng": np.array(json.dumps(self.rng.bit_generator.state))}
        for name in self.networks:
            state.update({f"{name}.{k}": v for k, v in getattr(self, name).params.items()})
        state.update({f"dual.{k}": v for k, v in self.duals.items()})
        for name in self.optimizers:
            state.update(getattr(self, name).state(name))
        return state

    def load_state_dict(self, state):
        for name in self.networks:
            for k in getattr(self, name).params:
                getattr(self, name).params[k][...] = state[f"{name}.{k}"]
        for k in self.duals:
            self.duals[k][...] = state[f"dual.{k}"]
        for name in self.optimizers:
            getattr(self, name).load(name, state)
        self.steps = int(state["steps"])
        self.rng.bit_generator.state = json.loads(str(state["rng"]))

    def save(self, path: str):
        """Write the learner to ``path`` (.npz) atomically: a temporary file, then a rename.

        The replay buffer is not saved: a reloaded learner acts identically, and
        learns on from whatever it observes next.
        """
        files.save_npz(path, self.state_dict())


def make_learner(preset: str, /, obs_dim: int, action_dim: int | tuple[int, ...], seed: int = 0,
                 **overrides) -> Learner:
    """A learner from a preset: ``ddpg``, ``d4pg``, ``dmpo``, ``dmpo_discrete`` or ``sac``.

    Args:
        preset: the PRESETS entry (positional).
        obs_dim: observation size O.
        action_dim: continuous: an int, the action size A (actions in [-1, 1]); dmpo_discrete: an int,
            the number of actions, or a tuple of head sizes (a product of categoricals).
        seed: an integer >= 0; seeds the learner's only generator (init, replay sampling, exploration).
        overrides: any other LearnerConfig field, e.g. ``critic_hidden=(32, 32)``.
    """
    checks.check(isinstance(preset, str) and preset in PRESETS,
                 f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    again = sorted(set(overrides) & set(SET_BY_THE_CALLER + ("kind",)))
    checks.check(not again, f"make_learner: {', '.join(again)} given as an override; the preset "
                            f"(once called kind), obs_dim and action_dim are make_learner's own arguments: "
                            f"pass each once")
    unknown = set(overrides) - {f.name for f in dataclasses.fields(LearnerConfig)}
    checks.check(not unknown, f"make_learner: unknown LearnerConfig fields {sorted(unknown)}")
    settings = dict(PRESETS[preset], **overrides)
    return Learner(LearnerConfig(preset=preset, obs_dim=obs_dim, action_dim=action_dim, **settings),
                   seed=seed)


# ---------------------------------------------------------------------------
# Checkpoints (files.py writes them atomically)
# ---------------------------------------------------------------------------
CHECKPOINT_VERSION = 4   # the layout of saved learners and controllers; raise it when that changes (3: the
                         # LearnerConfig field 'kind' became 'preset',
                         # the checkpoint holds its key and checksum; 4: the AgentConfig fields 'learner' and
                         # 'hla_learner' became 'learner_overrides' and 'hla_learner_overrides', the
                         # LearnerConfig fields 'discount' and 'init_temperature_param' became 'gamma'
                         # and 'init_eta_param', the array 'dual.temperature_param' 'dual.eta_param')


def check_checkpoint_version(stored, path: str):
    """Refuse a checkpoint written by another version of the code (ValueError naming the file and versions).

    Every training is named by a hash of the code and retrained when it changes, so old checkpoints are
    never converted: ``stored`` (the saved ``format_version`` array, or None if it has none) must equal
    :data:`CHECKPOINT_VERSION`.
    """
    stored = None if stored is None else np.asarray(stored)
    # int() of it took the string "3" and the float 3.7 for version 3
    if stored is not None and not (stored.ndim == 0 and stored.dtype.kind in "iu"):
        raise ValueError(f"{path}: its format_version is not an integer ({stored.dtype} "
                         f"{stored.tolist()!r}): not a checkpoint this program wrote")
    found = None if stored is None else int(stored)
    if found != CHECKPOINT_VERSION:
        written = "no format version (written before versions were stored)" if found is None else \
            f"format version {found}"
        raise ValueError(f"{path}: a checkpoint with {written}; this code reads format version "
                         f"{CHECKPOINT_VERSION} only: retrain it")


def config_from_json(text: str) -> LearnerConfig:
    """The LearnerConfig that ``state_dict`` stored as JSON (lists back to tuples)."""
    fields_ = files.parse_json(text)      # bounded: a ValueError for deep nesting or huge integers
    if isinstance(fields_.get("action_dim"), list):
        fields_["action_dim"] = tuple(fields_["action_dim"])
    return LearnerConfig(**fields_)


ZIP_MAGIC = b"PK\x03\x04"    # the first bytes of a zip archive, which an .npz is


def learner_from_state(state, source: str, prefix: str = "") -> Learner:
    """A learner from the arrays of its ``state_dict`` (``state``: a mapping, key -> array), checked first.

    The config must be the JSON ``state_dict`` stores and a valid LearnerConfig; every array that config
    needs must be present, of exactly its shape (nothing is broadcast), floating point (the weights, moments
    and duals; integers for the counts), and finite (and the
    ``format_version`` this code writes, ``check_checkpoint_version``); ``steps`` and the optimizers' step
    counts integers >= 0; the RNG state one of NumPy's. Anything else raises one ValueError naming ``source``
    (the file) and ``prefix + key``.
    """
    def fail(key, reason):
        raise ValueError(f"{source}: {prefix}{key} {reason} "
                         f"(not a checkpoint Learner.save wrote, or damaged)")

    if "config" not in state:
        fail("config", "is missing")
    check_checkpoint_version(state["format_version"] if "format_version" in state else None, source)
    try:
        config = config_from_json(str(state["config"]))
    except (ValueError, TypeError, AttributeError) as error:     # bad JSON, not a dict, bad or unknown fields
        fail("config", f"is not a LearnerConfig's JSON ({type(error).__name__}: {error})")
    learner = Learner(config)
    for key, expected in learner.state_dict().items():
        if key == "config":
            continue
        if key not in state:
            fail(key, "is missing")
        value = np.asarray(state[key])
        if value.shape != np.shape(expected):
            fail(key, f"has shape {value.shape}, its config needs exactly {np.shape(expected)}")
        if key == "rng":
            continue
        integer = np.asarray(expected).dtype.kind in "iu"
        # weights, moments and duals are floating point (Learner.save writes them so): booleans or integers
        # in their place are a forgery
        if value.dtype.kind not in ("iu" if integer else "f"):
            needed = "integers" if integer else "real numbers (floating point)"
            fail(key, f"has dtype {value.dtype}, needs {needed}")
        if not np.isfinite(value).all():
            fail(key, f"holds {int(np.size(value) - np.isfinite(value).sum())} non-finite values "
                      f"(NaN or inf)")
        if integer and (value < 0).any():
            fail(key, f"must be an integer >= 0, got {value}")
    try:
        files.parse_json(str(state["rng"]))     # bounded, before load_state_dict's json.loads
        learner.load_state_dict(state)
    # the RNG state (the only array not checked above)
    except (ValueError, TypeError, KeyError) as error:
        fail("rng", f"is not a NumPy bit generator's state ({type(error).__name__}: {error})")
    return learner


def load_learner(path: str) -> Learner:
    """A learner saved with ``Learner.save``: same parameters, optimizer state, duals, RNG and config.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: anything else wrong with the file, in one message that names it (and the array,
            when one is at fault): not an .npz, truncated or damaged, an array missing, of another
            shape than its config needs, or not finite (see ``learner_from_state``).
    """
    try:
        with files.open_regular(path) as f:      # a FIFO of the name is refused, never waited on
            start = f.read(len(ZIP_MAGIC))
    except files.StaleFile as error:
        raise ValueError(f"{path}: not a learner checkpoint ({error})") from None
    if start != ZIP_MAGIC:
        raise ValueError(f"{path}: not a learner checkpoint (Learner.save writes an .npz, a zip archive; "
                         f"this file does not start like one)")
    try:
        state = files.read_npz(path)             # sizes checked before anything is loaded
    except files.StaleFile as error:
        raise ValueError(f"{path}: not a readable learner checkpoint (truncated or damaged .npz): "
                         f"{error}") from None
    return learner_from_state(state, path)


# ---------------------------------------------------------------------------
# Performance plumbing (not part of the method): glibc's allocator settings, BLAS threads
# ---------------------------------------------------------------------------
def use_fast_allocator() -> bool:
    """Keep freed memory in the process (glibc only): twice the learner's speed on these machines.

    A learner step makes dozens of ~1 MB temporaries (20 sampled actions x 256
    states x 64 units). By default glibc returns each one to the OS when it
    is freed and maps fresh pages for the next, paying a page fault per 4 kB;
    raising the mmap and trim thresholds to 256 MB keeps them. Numerics do not
    change. Returns False (and does nothing) where glibc's mallopt is missing.
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
        return bool(libc.mallopt(M_MMAP_THRESHOLD, 256 << 20) and libc.mallopt(M_TRIM_THRESHOLD, 512 << 20))
    except (OSError, AttributeError):
        return False


def numpy_openblas():
    """(get, set) of the thread count of the OpenBLAS that NumPy's wheel bundles (its numpy.libs or
    numpy/.dylibs; NumPy 2's scipy_openblas or NumPy 1's openblas, ILP64), through ctypes; None where NumPy
    uses another BLAS (a conda or distribution build), whose threads are then the environment's."""
    import ctypes
    import glob
    import os

    root = os.path.dirname(np.__file__)
    for path in sorted(glob.glob(os.path.join(root + ".libs", "*openblas*"))
                       + glob.glob(os.path.join(root, ".dylibs", "*openblas*"))):
        try:
            lib = ctypes.CDLL(path)        # the copy NumPy loaded: the same file is not loaded twice
        except OSError:
            continue
        for prefix in ("scipy_openblas", "openblas"):
            get = getattr(lib, f"{prefix}_get_num_threads64_", None)
            set_ = getattr(lib, f"{prefix}_set_num_threads64_", None)
            if get is not None and set_ is not None:
                return get, set_
    return None


class one_blas_thread:
    """A block run at one BLAS thread, the count restored after it (a context manager): a training's float32
    products give other bits at other thread counts (docs/CROSS_CPU.md), and OPENBLAS_NUM_THREADS is read
    once, when NumPy is imported, too early for ``import hvac_hrl; hvac_hrl.train(...)`` to set it. Does
    nothing where NumPy's BLAS is not its wheel's OpenBLAS (numpy_openblas)."""

    def __enter__(self):
        self.found = numpy_openblas()
        if self.found is not None:
            self.before = self.found[0]()
            self.found[1](1)
        return self

    def __exit__(self, *exc):
        if self.found is not None:
            self.found[1](self.before)
        return False
