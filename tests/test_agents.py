"""agents.py behaviour: the projection, replay and n-step transitions, learning on small problems,
determinism, checkpoints and loud failure."""
import json
import math
import os
import stat
import warnings

import numpy as np
import pytest

import agents
import files

ATOMS = np.linspace(-10.0, 10.0, 21)   # dz = 1


# ---------------------------------------------------------------------------
# Categorical projection
# ---------------------------------------------------------------------------
def _hat_projection(atoms, probs, rewards, discounts):
    """The hat-function form written out (B, K, K): ACME's l2_project for a uniform support."""
    dz = atoms[1] - atoms[0]
    shifted = np.clip(rewards[:, None] + discounts[:, None] * atoms, atoms[0], atoms[-1])
    hat = np.clip(1.0 - np.abs(shifted[:, None, :] - atoms[None, :, None]) / dz, 0.0, 1.0)
    return np.sum(hat * probs[:, None, :], axis=2)


def test_projection_keeps_total_mass_and_matches_the_hat_form():
    rng = np.random.default_rng(0)
    probs = agents.softmax(rng.normal(size=(50, 21)))
    rewards, discounts = rng.normal(size=50) * 6, rng.uniform(0, 1, 50)
    out = agents.categorical_projection(ATOMS, probs, rewards, discounts)
    np.testing.assert_allclose(out.sum(axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(out, _hat_projection(ATOMS, probs, rewards, discounts), atol=1e-12)


def test_projection_clips_mass_to_the_end_atoms():
    probs = np.full((2, 21), 1 / 21)
    out = agents.categorical_projection(ATOMS, probs, np.array([100.0, -100.0]), np.ones(2))
    np.testing.assert_allclose(out[0], np.eye(21)[-1])
    np.testing.assert_allclose(out[1], np.eye(21)[0])


def test_projection_of_an_atom_exactly_on_a_support_point_loses_no_mass():
    probs = np.eye(21)[[10, 0, 20]]                              # all mass on z = 0, -10, 10
    out = agents.categorical_projection(ATOMS, probs, np.array([3.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    np.testing.assert_array_equal(out[0], np.eye(21)[13])        # 0 + 3 lands on the atom 3
    np.testing.assert_array_equal(out[1], np.eye(21)[0])         # the lowest atom stays
    np.testing.assert_array_equal(out[2], np.eye(21)[20])        # the highest atom stays


def test_projection_hand_computed_case():
    atoms = np.array([0.0, 1.0, 2.0])
    probs = np.array([[0.5, 0.5, 0.0]])
    # r = 0.25, d = 0.5: atoms go to 0.25 and 0.75 (the third has no mass):
    # 0.25 -> 0.75 on 0, 0.25 on 1; 0.75 -> 0.25 on 0, 0.75 on 1; each times 0.5
    out = agents.categorical_projection(atoms, probs, np.array([0.25]), np.array([0.5]))
    np.testing.assert_allclose(out, [[0.5, 0.5, 0.0]])
    out = agents.categorical_projection(atoms, np.array([[0.0, 1.0, 0.0]]), np.array([0.3]), np.array([1.0]))
    np.testing.assert_allclose(out, [[0.0, 0.7, 0.3]])


# ---------------------------------------------------------------------------
# Replay and n-step transitions
# ---------------------------------------------------------------------------
def test_replay_is_a_ring_that_overwrites_the_oldest():
    replay = agents.ReplayBuffer(5, 2, (1,))
    for start in (0, 3, 6):
        obs = np.arange(start, start + 3, dtype=float)[:, None].repeat(2, axis=1)
        replay.add(obs, obs[:, :1], obs[:, 0], np.ones(3), obs + 1)
    assert replay.size == 5
    assert sorted(replay.reward.tolist()) == [4.0, 5.0, 6.0, 7.0, 8.0]
    obs, action, reward, discount, next_obs = replay.sample(np.random.default_rng(0), 64)
    assert obs.shape == (64, 2) and action.shape == (64, 1) and reward.shape == (64,)
    np.testing.assert_array_equal(next_obs, obs + 1)
    assert set(reward.tolist()) <= {4.0, 5.0, 6.0, 7.0, 8.0}


def test_n_step_transitions_hand_computed_truncation_bootstraps():
    obs = np.arange(5.0)[:, None]                 # o_0 .. o_4
    actions = np.zeros((4, 1))
    rewards = np.array([1.0, 2.0, 3.0, 4.0])
    o, a, r, d, o2 = agents.n_step_transitions(obs, actions, rewards, n=2, gamma=0.5)
    np.testing.assert_allclose(r, [1 + 0.5 * 2, 2 + 0.5 * 3, 3 + 0.5 * 4, 4])
    # the last one: one step left, still bootstraps
    np.testing.assert_allclose(d, [0.25, 0.25, 0.25, 0.5])
    np.testing.assert_array_equal(o2[:, 0], [2, 3, 4, 4])
    np.testing.assert_array_equal(o[:, 0], [0, 1, 2, 3])


def test_n_step_transitions_termination_does_not_bootstrap():
    obs, actions, rewards = np.arange(4.0)[:, None], np.zeros((3, 1)), np.ones(3)
    _, _, r, d, _ = agents.n_step_transitions(obs, actions, rewards, n=2, gamma=0.9, terminated=True)
    np.testing.assert_allclose(r, [1.9, 1.9, 1.0])
    np.testing.assert_allclose(d, [0.81, 0.0, 0.0])


def test_n_step_transitions_keep_a_batch_axis():
    T, B = 6, 3
    obs = np.random.default_rng(0).normal(size=(T + 1, B, 2))
    rewards = np.ones((T, B))
    o, a, r, d, o2 = agents.n_step_transitions(obs, np.zeros((T, B, 1)), rewards, n=5, gamma=0.9)
    assert o.shape == (T * B, 2) and a.shape == (T * B, 1) and r.shape == (T * B,)
    np.testing.assert_allclose(r[:B], sum(0.9**i for i in range(5)))
    np.testing.assert_array_equal(o2[:B], obs[5])


# ---------------------------------------------------------------------------
# Learning on small problems (fixed budgets and seeds; thresholds far from the results)
# ---------------------------------------------------------------------------
FAST = dict(critic_hidden=(32, 32), policy_hidden=(32, 32), batch_size=64, min_replay=64, target_period=20,
            critic_lr=1e-3, policy_lr=1e-3)


def _bandit_context(rng, n):
    return rng.uniform(-1, 1, (n, 2))


def _bandit_reward(obs, action):
    best = np.stack([0.6 * obs[:, 0], -0.5 * obs[:, 1] + 0.2], axis=1)
    return -np.sum((action - best) ** 2, axis=1)


CONTINUOUS_BANDIT = {  # kind -> (overrides, greedy mean reward it must reach; random actions give about -0.8)
    "ddpg": dict(),
    "d4pg": dict(v_min=-4.0, v_max=1.0),
    "dmpo": dict(v_min=-4.0, v_max=1.0),
    "sac": dict(target_period=1, dual_lr=1e-3),    # Polyak every step (tau 0.005) as SAC; FAST rate for alpha
}


@pytest.mark.parametrize("kind", sorted(CONTINUOUS_BANDIT))
def test_continuous_learners_solve_a_contextual_bandit(kind):
    """One-step task: reward -||a - a*(s)||^2. Threshold: greedy mean reward >= -0.05 after 1,500 updates."""
    rng = np.random.default_rng(0)
    learner = agents.make_learner(kind, 2, 2, seed=0, **{**FAST, **CONTINUOUS_BANDIT[kind]})
    for _step in range(300):
        obs = _bandit_context(rng, 32)
        action = learner.act(obs, explore=True)
        learner.observe(obs, action, _bandit_reward(obs, action), np.zeros(32), obs)
        if learner.can_update:
            for _ in range(5):
                stats = learner.update()
    # every transition is terminal, the policy still learns
    assert stats["policy_skipped_total"] == 0.0
    obs = _bandit_context(rng, 1000)
    reward = float(np.mean(_bandit_reward(obs, learner.act(obs, explore=False))))
    print(f"{kind} bandit greedy reward {reward:.4f}")
    assert reward >= -0.05


def _point_mass_episode(learner, rng, n, explore):
    """A point mass pushed toward the origin: x += 0.3 a for 10 steps, reward -x^2, x_0 ~ U(-1, 1).

    Returns (obs (11, n, 2), actions (10, n, 1), rewards (10, n)); obs = (x, t / 10).
    """
    x = rng.uniform(-1, 1, n)
    obs_list, act_list, rew_list = [], [], []
    for t in range(10):
        obs = np.stack([x, np.full(n, t / 10)], axis=1)
        a = learner.act(obs, explore)[:, 0]
        x = x + 0.3 * a
        obs_list.append(obs), act_list.append(a[:, None]), rew_list.append(-x**2)
    obs_list.append(np.stack([x, np.ones(n)], axis=1))
    return np.array(obs_list), np.array(act_list), np.array(rew_list)


POINT_MASS = {"ddpg": dict(), "d4pg": dict(v_min=-10.0, v_max=1.0), "dmpo": dict(v_min=-10.0, v_max=1.0),
              "sac": CONTINUOUS_BANDIT["sac"]}


@pytest.mark.parametrize("kind", sorted(POINT_MASS))
def test_continuous_learners_control_a_point_mass(kind):
    """Ten steps; doing nothing returns about -3.4, the best policy about -0.14. Threshold: >= -0.8."""
    rng = np.random.default_rng(1)
    learner = agents.make_learner(kind, 2, 1, seed=1, **{**FAST, **POINT_MASS[kind]})
    for _episode in range(60):
        obs, actions, rewards = _point_mass_episode(learner, rng, 32, explore=True)
        learner.observe(*agents.n_step_transitions(obs, actions, rewards, n=3, gamma=0.95, terminated=True))
        if learner.can_update:
            for _ in range(30):
                learner.update()
    returns = _point_mass_episode(learner, rng, 500, explore=False)[2].sum(axis=0)
    print(f"{kind} point mass greedy return {np.mean(returns):.3f}")
    assert np.mean(returns) >= -0.8


# These tasks end every transition (or some) in a terminal state whose next_obs is a state the critic is
# trained on: the presets' own policy_on_terminal (True, ACME's) lets the policy learn there. The
# dmpo_discrete preset used to say False (the HLA's choice), and on a bandit it never trained its policy.
DISCRETE_FAST = dict(FAST, v_min=-1.0, v_max=2.0)


def test_discrete_mpo_finds_the_best_arm_of_a_contextual_bandit():
    """4 contexts x 5 arms, every transition terminal, the preset as it is; threshold: the greedy arm
    is the best one in all 4 contexts (chance: 1 in 5 per context), and no policy step was skipped."""
    rng = np.random.default_rng(2)
    table = rng.uniform(0, 1, (4, 5))
    learner = agents.make_learner("dmpo_discrete", 4, 5, seed=2, **DISCRETE_FAST)
    for _step in range(150):
        context = rng.integers(0, 4, 32)
        obs = np.eye(4)[context]
        arm = learner.act(obs, explore=True)
        learner.observe(obs, arm, table[context, arm], np.zeros(32), obs)
        if learner.can_update:
            for _ in range(5):
                stats = learner.update()
    assert stats["policy_skipped"] == 0.0 and stats["policy_skipped_total"] == 0.0
    greedy = learner.act(np.eye(4), explore=False)
    np.testing.assert_array_equal(greedy, table.argmax(axis=1))


def test_a_policy_step_skipped_on_all_terminal_data_warns_once_and_shows_in_the_stats():
    """policy_on_terminal=False (the HLA's choice) on a batch that is all terminal: no row qualifies, so the
    policy cannot move; update() says so once (a warning naming the learner) and in every step's stats."""
    learner = agents.make_learner("dmpo_discrete", 3, (2, 3), seed=0, policy_on_terminal=False,
                                  **dict(FAST, batch_size=32, min_replay=32))
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 3))
    learner.observe(obs, learner.act(obs, explore=True), rng.normal(size=64), np.zeros(64), obs)
    policy_before = learner.policy.flat.copy()
    with pytest.warns(RuntimeWarning,
                      match=r"'dmpo_discrete'.*skipped its policy step.*policy_on_terminal=False"):
        first = learner.update()
    assert first["policy_skipped"] == 1.0 and first["policy_skipped_total"] == 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")           # the second skip is counted, not warned again
        second = learner.update()
    assert second["policy_skipped"] == 1.0 and second["policy_skipped_total"] == 2.0
    np.testing.assert_array_equal(learner.policy.flat, policy_before)


def test_discrete_mpo_with_two_heads_finds_the_best_pair():
    """Reward R1[c, a1] + R2[c, a2] over heads (3, 2); threshold: both heads right in all 3 contexts."""
    rng = np.random.default_rng(3)
    r1, r2 = rng.uniform(0, 1, (3, 3)), rng.uniform(0, 1, (3, 2))
    learner = agents.make_learner("dmpo_discrete", 3, (3, 2), seed=3, **DISCRETE_FAST)
    for _step in range(150):
        context = rng.integers(0, 3, 32)
        obs = np.eye(3)[context]
        a = learner.act(obs, explore=True)
        learner.observe(obs, a, r1[context, a[:, 0]] + r2[context, a[:, 1]], np.zeros(32), obs)
        if learner.can_update:
            for _ in range(5):
                learner.update()
    greedy = learner.act(np.eye(3), explore=False)
    np.testing.assert_array_equal(greedy[:, 0], r1.argmax(axis=1))
    np.testing.assert_array_equal(greedy[:, 1], r2.argmax(axis=1))


def test_discrete_mpo_finds_the_best_action_of_a_chain():
    """States 0..4; 'left' pays 0.1 and ends the episode, 'right' moves on and pays 1 past state 4.
    With gamma = 0.9, going right is worth 0.9^(4-s) >= 0.66 > 0.1 everywhere: the greedy action
    must be 'right' in all five states (it needs bootstrapping across up to four steps)."""
    rng = np.random.default_rng(4)
    learner = agents.make_learner("dmpo_discrete", 5, 2, seed=4, **DISCRETE_FAST)
    for _step in range(400):
        state = rng.integers(0, 5, 32)
        action = learner.act(np.eye(5)[state], explore=True)
        right = action == 1
        next_state = np.minimum(state + 1, 4)
        reward = np.where(right, np.where(state == 4, 1.0, 0.0), 0.1)
        discount = np.where(right & (state < 4), 0.9, 0.0)
        learner.observe(np.eye(5)[state], action, reward, discount, np.eye(5)[next_state])
        if learner.can_update:
            for _ in range(3):
                learner.update()
    np.testing.assert_array_equal(learner.act(np.eye(5), explore=False), np.ones(5))


# ---------------------------------------------------------------------------
# Determinism, checkpoints, errors
# ---------------------------------------------------------------------------
def _trained(kind, action_dim, seed, updates=30):
    learner = agents.make_learner(kind, 3, action_dim, seed=seed, **FAST)
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(300, 3))
    learner.observe(obs, learner.act(obs, explore=True), rng.normal(size=300), np.full(300, 0.9),
                    rng.normal(size=(300, 3)))
    for _ in range(updates):
        learner.update()
    return learner


@pytest.mark.parametrize("kind,action_dim",
                         [("ddpg", 2), ("d4pg", 2), ("dmpo", 2), ("dmpo_discrete", (2, 3))])
def test_same_seed_same_weights_bit_for_bit(kind, action_dim):
    a, b = _trained(kind, action_dim, 7), _trained(kind, action_dim, 7)
    for net in ("critic", "policy"):
        for key in getattr(a, net).params:
            np.testing.assert_array_equal(getattr(a, net).params[key], getattr(b, net).params[key])
    c = _trained(kind, action_dim, 8)
    assert not np.array_equal(a.policy.params["W0"], c.policy.params["W0"])


@pytest.mark.parametrize("kind,action_dim",
                         [("ddpg", 2), ("d4pg", 2), ("dmpo", 2), ("dmpo_discrete", (2, 3))])
def test_save_and_load_round_trip(tmp_path, kind, action_dim):
    learner = _trained(kind, action_dim, 5)
    path = tmp_path / f"{kind}.npz"
    learner.save(str(path))
    loaded = agents.load_learner(str(path))
    assert loaded.config == learner.config and loaded.steps == learner.steps
    obs = np.random.default_rng(0).normal(size=(20, 3))
    np.testing.assert_array_equal(loaded.act(obs, explore=False), learner.act(obs, explore=False))
    np.testing.assert_array_equal(loaded.act(obs, explore=True), learner.act(obs, explore=True))
    # optimizer state and duals came along: the next update is identical given the same data
    rng = np.random.default_rng(1)
    actions = learner.act(obs, explore=False)         # greedy: leaves both generators where they are
    data = (obs, actions, rng.normal(size=20), np.full(20, 0.9), obs)
    for each in (learner, loaded):
        each.replay = agents.ReplayBuffer(1000, 3, each.replay.action.shape[1:], each.replay.action.dtype)
        each.observe(*data)
        each.config.min_replay = each.config.batch_size = 20
    learner.update(), loaded.update()
    np.testing.assert_array_equal(loaded.policy.params["W0"], learner.policy.params["W0"])
    assert not list(tmp_path.glob("*.tmp"))


def test_a_nan_stops_the_learner_with_its_name_the_loss_and_the_step():
    learner = _trained("d4pg", 2, 0, updates=3)
    learner.critic.params["W1"][0, 0] = np.nan
    with pytest.raises(agents.NonFiniteError, match=r"learner 'd4pg': critic_loss is nan at learner step 4"):
        learner.update()


def test_a_diverging_dual_is_caught():
    learner = _trained("dmpo", 2, 0, updates=3)
    learner.duals["eta_param"][:] = np.inf
    with pytest.raises(agents.NonFiniteError, match="learner 'dmpo'"):
        learner.update()


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="preset must be one of"):
        agents.make_learner("ppo", 3, 2)
    with pytest.raises(ValueError, match="unknown LearnerConfig fields"):
        agents.make_learner("dmpo", 3, 2, learning_rate=1.0)
    with pytest.raises(ValueError, match="v_max must be > v_min"):
        agents.make_learner("d4pg", 3, 2, v_min=1.0, v_max=0.0)
    with pytest.raises(ValueError, match=r"gamma must be a finite number >= 0 and <= 1"):
        agents.make_learner("dmpo", 3, 2, gamma=1.5)
    learner = agents.make_learner("dmpo", 3, 2)
    with pytest.raises(ValueError, match=r"shape \(B, 3\)"):
        learner.act(np.zeros((4, 5)), explore=False)
    with pytest.raises(ValueError, match="finite"):
        learner.act(np.full((1, 3), np.nan), explore=False)
    with pytest.raises(ValueError, match="finite"):
        learner.observe(np.zeros((1, 3)), np.zeros((1, 2)), [np.nan], [0.9], np.zeros((1, 3)))
    with pytest.raises(RuntimeError, match="needs 1000 transitions"):
        learner.update()
    discrete = agents.make_learner("dmpo_discrete", 3, (2, 3))
    with pytest.raises(ValueError, match="discrete actions must be in"):
        discrete.observe(np.zeros((1, 3)), [[0, 3]], [0.0], [0.9], np.zeros((1, 3)))


@pytest.mark.parametrize("overrides, match", [
    (dict(v_max=1e300), r"LearnerConfig\(dmpo\)\.v_max must be a finite number >= -1e\+06 and <= 1e\+06"),
    (dict(num_atoms=10**12), r"num_atoms must be an integer in 2\.\.1001"),
    (dict(num_samples=10**12), r"num_samples must be an integer in 1\.\.1024"),
    (dict(replay_size=10**12), r"replay_size must be an integer in 1\.\.10000000"),
    (dict(batch_size=10**9), r"batch_size must be an integer in 1\.\.65536"),
    (dict(critic_hidden=(10**9,)), r"critic_hidden must be a tuple of integer layer widths in 1\.\.4096"),
    (dict(preset="ddpg"), r"make_learner: preset given as an override; the preset .* own arguments"),
    (dict(kind="ddpg"), r"make_learner: kind given as an override"),
])
def test_sizes_that_exhaust_memory_or_break_the_arithmetic_are_refused_by_name(overrides, match):
    """A v_max of 1e300 crashed the first update in bincount, 10^12 atoms, samples or replay asked for TiB,
    and a preset passed twice gave a raw TypeError: each is a ValueError naming the field and its range."""
    with pytest.raises(ValueError, match=match):
        agents.make_learner("dmpo", 4, 2, **overrides)


def test_actions_have_the_documented_shapes_and_ranges():
    obs = np.random.default_rng(0).normal(size=(50, 3)) * 5
    for kind in ("ddpg", "d4pg", "dmpo"):
        learner = agents.make_learner(kind, 3, 2)
        for explore in (True, False):
            a = learner.act(obs, explore)
            assert a.shape == (50, 2) and a.min() >= -1.0 and a.max() <= 1.0
    assert agents.make_learner("dmpo_discrete", 3, 5).act(obs, True).shape == (50,)
    a = agents.make_learner("dmpo_discrete", 3, (4, 8)).act(obs, True)
    assert a.shape == (50, 2) and a[:, 0].max() < 4 and a[:, 1].max() < 8


def test_presets_differ_in_the_critic_and_the_policy_update_only():
    assert agents.PRESETS["ddpg"] == dict(critic="scalar", policy="dpg")
    assert agents.PRESETS["d4pg"] == dict(critic="categorical", policy="dpg")
    assert agents.PRESETS["dmpo"] == dict(critic="categorical", policy="mpo")
    config = agents.make_learner("dmpo", 3, 2).config
    assert (config.gamma, config.batch_size, config.n_step, config.target_period) == (0.99, 256, 5, 100)
    assert (config.epsilon, config.epsilon_mean, config.num_atoms, config.clip_norm) == (0.1, 0.01, 51, 40.0)
    assert math.isclose(config.critic_lr, 1e-4) and math.isclose(config.dual_lr, 1e-2)


# ---------------------------------------------------------------------------
# Atomic writes
# ---------------------------------------------------------------------------
def _write_text(text):
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    return write


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_write_gives_the_file_the_users_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        files.atomic_write(str(tmp_path / "out.txt"), _write_text("hello"))
        files.save_npz(str(tmp_path / "out.npz"), {"x": np.arange(3)})
    finally:
        os.umask(old)
    assert (tmp_path / "out.txt").read_text() == "hello"
    assert stat.S_IMODE(os.stat(tmp_path / "out.txt").st_mode) == mode
    assert stat.S_IMODE(os.stat(tmp_path / "out.npz").st_mode) == mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz", "out.txt"]


@pytest.mark.parametrize("error", [OSError("disk full"), KeyboardInterrupt()])
def test_a_failed_atomic_write_leaves_the_old_file_and_no_temp_file(tmp_path, error):
    path = tmp_path / "out.txt"
    path.write_text("old")
    seen = []

    def write(tmp):
        seen.append(tmp)
        with open(tmp, "w") as f:
            f.write("half")
        raise error
    with pytest.raises(type(error)):
        files.atomic_write(str(path), write)
    assert files.TMP_PATTERN.match(os.path.basename(seen[0])) and ".out.txt." in seen[0]
    assert os.path.dirname(seen[0]) == str(tmp_path)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


# ---------------------------------------------------------------------------
# Config and input validation: each of these was accepted before
# ---------------------------------------------------------------------------
NAN_FIELDS = ["policy_lr", "critic_lr", "dual_lr", "clip_norm", "epsilon", "epsilon_mean", "epsilon_std",
              "epsilon_policy", "min_scale", "init_scale", "sigma", "gamma", "v_min", "v_max",
              "init_eta_param", "init_alpha_mean_param", "init_alpha_std_param"]


@pytest.mark.parametrize("name", NAN_FIELDS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_config_rejects_nan_and_inf_naming_the_field(name, value):
    with pytest.raises(ValueError, match=rf"LearnerConfig\(dmpo\)\.{name} must be .*got {value}"):
        agents.LearnerConfig(**{name: value})


@pytest.mark.parametrize("name,value,allowed", [
    ("batch_size", 2.5, r"an integer in 1\.\.65536"), ("n_step", 5.0, r"an integer in 1\.\.1000"),
    ("num_atoms", 1, r"an integer in 2\.\.1001"), ("obs_dim", True, r"an integer in 1\.\.4096"),
    ("min_replay", -1, r"an integer in 0\.\.10000000"), ("target_period", 0, r"an integer in 1\.\."),
    ("policy_lr", 0.0, "a finite number > 0"), ("sigma", -0.1, "a finite number >= 0"),
    ("gamma", 1.01, "a finite number >= 0 and <= 1"),
    ("clip_norm", "40", "a finite number > 0"),
    ("critic_hidden", (64, 0), r"a tuple of integer layer widths in 1\.\."),
    ("critic_hidden", (64.5,), "a tuple of integer layer widths in"), ("discrete", "yes", "True or False"),
    ("policy_on_terminal", 1, "True or False"), ("action_dim", 2.5, r"an integer in 1\.\.4096"),
    ("action_dim", 0, r"an integer in 1\.\.4096"), ("dtype", "float16", "one of"),
])
def test_config_rejects_wrong_types_and_ranges(name, value, allowed):
    with pytest.raises(ValueError, match=rf"{name} must be {allowed}"):
        agents.LearnerConfig(**{name: value})


def test_config_accepts_numpy_scalars_and_json_lists():
    config = agents.LearnerConfig(batch_size=np.int64(64), critic_lr=np.float32(1e-3), critic_hidden=[8, 8])
    assert config.critic_hidden == (8, 8)
    assert agents.config_from_json(__import__("json").dumps(__import__("dataclasses").asdict(config))) \
        == config


def test_explore_must_be_a_bool():
    learner = agents.make_learner("dmpo", 3, 2)
    with pytest.raises(ValueError, match="explore must be True or False, got 'no'"):
        learner.act(np.zeros((1, 3)), explore="no")
    assert learner.act(np.zeros((1, 3)), explore=np.bool_(False)).shape == (1, 2)


@pytest.mark.parametrize("discount", [-0.5, 1.5, math.nan])
def test_replay_rejects_discounts_outside_zero_one(discount):
    learner = agents.make_learner("dmpo", 3, 2)
    with pytest.raises(ValueError, match=r"dmpo: .*discounts"):
        learner.observe(np.zeros((2, 3)), np.zeros((2, 2)), [0.0, 0.0], [0.9, discount], np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"discounts must be in \[0, 1\]"):
        learner.replay.add(np.zeros((1, 3)), np.zeros((1, 2)), [0.0], [discount], np.zeros((1, 3)))
    assert learner.replay.size == 0


def test_replay_rejects_non_finite_rewards():
    replay = agents.ReplayBuffer(10, 3, (2,))
    with pytest.raises(ValueError, match="rewards must be finite"):
        replay.add(np.zeros((1, 3)), np.zeros((1, 2)), [math.inf], [0.9], np.zeros((1, 3)))


@pytest.mark.parametrize("kind,action_dim", [("dmpo", 2), ("d4pg", 2), ("dmpo_discrete", (2, 3))])
def test_policy_on_terminal_false_leaves_terminal_next_states_out_of_the_policy_loss(kind, action_dim):
    def policy_after_one_update(policy_on_terminal, discount):
        learner = agents.make_learner(kind, 3, action_dim, seed=0, policy_on_terminal=policy_on_terminal,
                                      **dict(FAST, batch_size=32, min_replay=32))
        rng = np.random.default_rng(0)
        obs = rng.normal(size=(64, 3))
        learner.observe(obs, learner.act(obs, explore=True), rng.normal(size=64), discount,
                        rng.normal(size=(64, 3)))
        critic_before = learner.critic.params["W0"].copy()
        learner.update()
        assert not np.array_equal(learner.critic.params["W0"], critic_before)   # the critic learns either way
        return learner.policy.params["W0"].copy(), learner
    terminal = np.zeros(64)
    before = agents.make_learner(kind, 3, action_dim, seed=0, **dict(FAST, batch_size=32, min_replay=32))
    with pytest.warns(RuntimeWarning, match="skipped its policy step"):
        unchanged, learner = policy_after_one_update(False, terminal)
    np.testing.assert_array_equal(unchanged, before.policy.params["W0"])
    assert not np.array_equal(policy_after_one_update(True, terminal)[0], before.policy.params["W0"])
    assert not np.array_equal(policy_after_one_update(False, np.full(64, 0.9))[0], before.policy.params["W0"])


def test_bench_only_with_no_matching_figure_fails_loudly(capsys):
    import bench
    with pytest.raises(SystemExit) as exit_info:
        bench.main(["--only", "nosuch"])
    assert exit_info.value.code != 0
    assert "--only 'nosuch' matches no figure" in capsys.readouterr().err
    assert bench.update_sizes("dmpo_discrete")[1] == (4, 6)     # the HLA's real heads: 4 patterns x 6 goals


def test_a_checkpoint_of_another_format_version_is_refused_by_name(tmp_path):
    learner = _trained("dmpo", 2, 5)
    learner.save(str(tmp_path / "now.npz"))
    assert agents.load_learner(str(tmp_path / "now.npz")).config == learner.config
    state = learner.state_dict()
    assert int(state["format_version"]) == agents.CHECKPOINT_VERSION
    files.save_npz(str(tmp_path / "other.npz"),
                   dict(state, format_version=np.array(agents.CHECKPOINT_VERSION + 1)))
    unversioned = {k: v for k, v in state.items() if k != "format_version"}
    files.save_npz(str(tmp_path / "unversioned.npz"), unversioned)
    for name, words in (("other", f"format version {agents.CHECKPOINT_VERSION + 1}"),
                        ("unversioned", "no format version")):
        path = str(tmp_path / f"{name}.npz")
        with pytest.raises(ValueError, match=words) as error:
            agents.load_learner(path)
        assert path in str(error.value) \
            and f"reads format version {agents.CHECKPOINT_VERSION}" in str(error.value)



def test_a_checkpoint_of_the_old_dual_and_field_names_is_refused_as_version_3(tmp_path):
    """Version 4 renamed MPO's dual array dual.temperature_param to dual.eta_param and the LearnerConfig
    fields discount and init_temperature_param to gamma and init_eta_param: a learner saved before (format
    version 3, those names) is refused by its version, with what to do, not loaded nor a KeyError."""
    state = _trained("dmpo", 2, 5).state_dict()
    old = {k.replace("eta_param", "temperature_param"): v for k, v in state.items()}
    config = json.loads(str(state["config"]))
    config["discount"], config["init_temperature_param"] = config.pop("gamma"), config.pop("init_eta_param")
    old.update(config=np.array(json.dumps(config)), format_version=np.array(3))
    assert "dual.temperature_param" in old and "dual.eta_param" not in old
    path = str(tmp_path / "v3.npz")
    files.save_npz(path, old)
    with pytest.raises(ValueError, match=r"a checkpoint with format version 3; this code reads format "
                                         r"version 4 only: retrain it"):
        agents.load_learner(path)

def test_every_preset_keeps_acmes_policy_on_terminal():
    """The HLA's policy_on_terminal=False lives in its configuration (hvac_hrl.HLA_LEARNER,
    tested there), not in the general dmpo_discrete preset."""
    for kind, action_dim in (("ddpg", 2), ("d4pg", 2), ("dmpo", 2), ("dmpo_discrete", (4, 6))):
        assert "policy_on_terminal" not in agents.PRESETS[kind]
        assert agents.make_learner(kind, 3, action_dim).config.policy_on_terminal is True


# ---------------------------------------------------------------------------
# Flat parameter buffers, Adam, clipping, ELU (the speed-ups keep the arithmetic)
# ---------------------------------------------------------------------------
def test_flat_views_share_one_buffer_and_copy_the_values():
    arrays = {"W": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.array([7.0, 8.0], np.float32)}
    views = agents.FlatViews(arrays)
    np.testing.assert_array_equal(views.flat, [0, 1, 2, 3, 4, 5, 7, 8])
    views["b"][1] = -1.0                                         # a write through a view reaches the buffer
    assert views.flat[-1] == -1.0 and arrays["b"][1] == 8.0      # and the inputs were copied, not aliased
    np.testing.assert_array_equal(agents.flatten_like({"b": views["b"], "W": views["W"]}, views), views.flat)
    with pytest.raises(ValueError, match="one dtype"):
        agents.FlatViews({"a": np.zeros(2, np.float32), "b": np.zeros(2)})
    with pytest.raises(ValueError, match="gradients for"):
        agents.flatten_like({"W": views["W"]}, views)
    with pytest.raises(ValueError, match="gradient W has shape"):
        agents.flatten_like({"W": views["W"].T, "b": views["b"]}, views)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_learner_keeps_its_views_and_learns_like_the_original(how):
    import copy
    import pickle
    learner = _trained("dmpo", 2, 0, updates=3)
    twin = copy.deepcopy(learner) if how == "deepcopy" else pickle.loads(pickle.dumps(learner))
    for net in (twin.critic, twin.policy, twin.critic_target):
        assert all(np.shares_memory(view, net.flat) for view in net.params.values())
    assert all(np.shares_memory(view, twin.duals.flat) for view in twin.duals.values())
    assert all(np.shares_memory(view, twin.critic_opt.m.flat) for view in twin.critic_opt.m.values())
    assert not np.shares_memory(twin.critic.flat, learner.critic.flat)
    learner.update(), twin.update()
    for name in ("critic", "policy", "critic_target", "policy_target"):
        np.testing.assert_array_equal(getattr(twin, name).flat, getattr(learner, name).flat)
    np.testing.assert_array_equal(twin.duals.flat, learner.duals.flat)


def test_adam_on_the_flat_buffer_is_the_textbook_update():
    rng = np.random.default_rng(0)
    params = agents.FlatViews({"W": rng.normal(size=(3, 2)), "b": rng.normal(size=2)})
    flat = params.flat
    start, adam = flat.copy(), agents.Adam(params, lr=0.1)
    grads = [rng.normal(size=flat.size) for _ in range(3)]
    m, v, p = np.zeros(flat.size), np.zeros(flat.size), start.copy()
    for t, g in enumerate(grads, 1):
        adam.step(flat, g)
        m, v = 0.9 * m + 0.1 * g, 0.999 * v + 0.001 * g * g
        p -= 0.1 * (m / (1 - 0.9 ** t)) / (np.sqrt(v / (1 - 0.999 ** t)) + 1e-8 / math.sqrt(1 - 0.999 ** t))
    np.testing.assert_allclose(flat, p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(adam.m["W"].ravel(), m[:6], rtol=1e-12)   # the moments keep their named views


def test_clipping_scales_the_whole_flat_gradient_to_the_norm():
    g = np.array([3.0, 4.0, 0.0, 12.0])                         # ||g|| = 13
    clipped, norm = agents.clip_by_global_norm(g, 6.5)
    assert norm == 13.0
    np.testing.assert_allclose(clipped, g / 2)
    same, _ = agents.clip_by_global_norm(g, 20.0)
    assert same is g


def test_elu_is_its_definition_and_the_shared_zeros_stay_zero():
    x = np.array([[-30.0, -1.0, -1e-9, 0.0], [1e-9, 0.5, 2.0, 40.0]], np.float32)
    y, negative_part = agents.elu_forward(x)
    np.testing.assert_array_equal(y, np.where(x > 0, x, np.expm1(np.minimum(x, 0))))
    zeros = agents.shared_zeros(x)
    assert zeros.shape == x.shape and not zeros.flags.writeable and not zeros.any()
    with pytest.raises(ValueError):
        zeros[0, 0] = 1.0


def test_a_non_finite_parameter_is_named():
    learner = _trained("dmpo", 2, 0, updates=3)
    learner.policy.params["W1"][0, 0] = np.inf
    with pytest.raises(agents.NonFiniteError, match=r"parameter policy.W1 is (inf|nan)"):
        learner._check_parameters()


def test_categorical_mixture_is_the_softmax_mixture_and_its_means():
    rng = np.random.default_rng(4)
    atoms = np.linspace(-2.0, 3.0, 7)
    logits = rng.normal(size=(5, 3, 7)) * 4.0
    logits[0, 1, 2] = 300.0                                    # exp would overflow without a shift
    weights = rng.uniform(0, 1, (5, 3))
    q, mixture = agents.categorical_mixture(logits, weights, atoms)
    probs = agents.softmax(logits)
    np.testing.assert_allclose(q, probs @ atoms, rtol=1e-12)
    np.testing.assert_allclose(mixture, np.einsum("bm,bmk->bk", weights, probs), rtol=1e-12)
    assert np.isclose(q[0, 1], atoms[2])


def test_categorical_mixture_stays_finite_where_exp_z_would_overflow():
    """float32 at ACME's support (+-150): a logit 86 above its row's mean keeps exp's total finite, but
    exp x 150 overflows; Q must be the softmax's (here all mass on the top atom), not inf."""
    atoms = np.linspace(-150.0, 150.0, 51).astype(np.float32)
    logits = np.random.default_rng(5).normal(size=(4, 3, 51)).astype(np.float32)
    logits[1, 2, -1] = logits[1, 2].mean() + 86.0 * 51 / 50         # 86 above the row's mean with it in
    weights = np.full((4, 3), 1.0 / 3, np.float32)
    q, mixture = agents.categorical_mixture(logits, weights, atoms)
    probs = agents.softmax(logits.astype(np.float64))
    assert np.isfinite(q).all() and np.isfinite(mixture).all()
    np.testing.assert_allclose(q, probs @ atoms, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(mixture, np.einsum("bm,bmk->bk", weights, probs), rtol=1e-4, atol=1e-6)
    assert np.isclose(q[1, 2], 150.0)


def test_box_muller_normals_are_standard_normal_and_repeatable():
    a = agents.standard_normal(np.random.default_rng(7), (3, 100_001), np.float32)
    b = agents.standard_normal(np.random.default_rng(7), (3, 100_001), np.float32)
    assert a.shape == (3, 100_001) and a.dtype == np.float32 and np.array_equal(a, b)
    z = a.astype(np.float64).ravel()
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01          # 3e5 samples: se 0.002 and 0.0013
    assert abs(np.mean(z > 1.0) - 0.158655) < 0.003 and abs(np.mean(z ** 4) - 3.0) < 0.06
    assert np.isfinite(z).all() and np.abs(z).max() < 5.8
    odd = agents.standard_normal(np.random.default_rng(7), (5,), np.float64)
    assert odd.shape == (5,) and odd.dtype == np.float64


# ---------------------------------------------------------------------------
# Configs, checkpoints and observe() refuse what they used to coerce or accept
# ---------------------------------------------------------------------------
def test_min_replay_above_replay_size_is_refused_naming_both():
    with pytest.raises(ValueError, match=r"min_replay must be <= replay_size = 500 .*got 600"):
        agents.LearnerConfig(replay_size=500, min_replay=600, batch_size=64)
    assert agents.LearnerConfig(replay_size=500, min_replay=500, batch_size=64).min_replay == 500


def _saved(tmp_path, kind="dmpo", action_dim=2):
    learner = _trained(kind, action_dim, 0, updates=3)
    path = tmp_path / "learner.npz"
    learner.save(str(path))
    return learner, path


def _rewritten(tmp_path, change):
    """A copy of a saved checkpoint with ``change(state)`` applied to its arrays."""
    _, path = _saved(tmp_path)
    with np.load(path) as data:
        state = {key: data[key] for key in data.files}
    change(state)
    bad = tmp_path / "bad.npz"
    files.save_npz(str(bad), state)
    return bad


def _nan_weight(state):
    state["policy.W0"] = state["policy.W0"].copy()
    state["policy.W0"][0, 0] = np.nan


def _inf_moment(state):
    state["critic_opt.v.b1"] = np.full_like(state["critic_opt.v.b1"], np.inf)


@pytest.mark.parametrize("change,match", [
    (lambda s: s.pop("critic.W1"), r"critic\.W1 is missing"),
    (lambda s: s.pop("config"), r"config is missing"),
    (lambda s: s.update(config=np.array("{not json")),
     r"config is not a LearnerConfig's JSON \(JSONDecodeError"),
    (lambda s: s.update(config=np.array('{"bogus": 1}')),
     r"config is not a LearnerConfig's JSON \(TypeError"),
    (lambda s: s.update(config=np.array('[1, 2]')), r"config is not a LearnerConfig's JSON"),
    (lambda s: s.update(config=np.array('{"batch_size": -5}')),
     r"config is not a LearnerConfig's JSON .*batch_size"),
    (lambda s: s.update({"policy.W0": s["policy.W0"][:1]}),
     r"policy\.W0 has shape \(1, 32\), its config needs "
     r"exactly \(3, 32\)"),
    (lambda s: s.update({"dual.eta_param": np.zeros(())}), r"dual\.eta_param has shape \(\)"),
    (_nan_weight, r"policy\.W0 holds 1 non-finite values"),
    (_inf_moment, r"critic_opt\.v\.b1 holds 32 non-finite values"),
    (lambda s: s.update(steps=np.array(-3)), r"steps must be an integer >= 0"),
    (lambda s: s.update(steps=np.array(2.5)), r"steps has dtype float64, needs integers"),
    (lambda s: s.update({"critic.b0": np.array(["a"] * 32)}),
     r"critic\.b0 has dtype <U1, needs real numbers"),
    (lambda s: s.update(rng=np.array('{"bit_generator": "nope"}')),
     r"rng is not a NumPy bit generator's state"),
])
def test_load_learner_turns_every_bad_array_into_one_error_naming_the_file_and_the_key(tmp_path, change,
                                                                                         match):
    bad = _rewritten(tmp_path, change)
    with pytest.raises(ValueError, match=rf"^{__import__('re').escape(str(bad))}: {match}"):
        agents.load_learner(str(bad))


def test_load_learner_refuses_files_that_are_not_checkpoints_naming_them(tmp_path):
    _, path = _saved(tmp_path)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(ValueError, match=rf"{junk}: not a learner checkpoint") as error:
        agents.load_learner(str(junk))
    assert "allow_pickle" not in str(error.value)
    content = path.read_bytes()
    for cut in (10, len(content) // 2, len(content) - 30):
        truncated = tmp_path / f"truncated{cut}.npz"
        truncated.write_bytes(content[:cut])
        with pytest.raises(ValueError, match=rf"{truncated}: not a readable learner checkpoint"):
            agents.load_learner(str(truncated))
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=rf"{empty}: not a learner checkpoint"):
        agents.load_learner(str(empty))
    with pytest.raises(FileNotFoundError):
        agents.load_learner(str(tmp_path / "missing.npz"))


def test_a_wrongly_shaped_weight_is_not_broadcast_even_where_it_could_be(tmp_path):
    """(1, 64) broadcasts into (4, 64) in NumPy; a checkpoint must hold exactly the shape its config needs."""
    learner = agents.make_learner("dmpo", 4, 2, seed=0)
    path = tmp_path / "learner.npz"
    learner.save(str(path))
    with np.load(path) as data:
        state = {key: data[key] for key in data.files}
    assert state["policy.W0"].shape == (4, 64)
    state["policy.W0"] = state["policy.W0"][:1]
    files.save_npz(str(path), state)
    with pytest.raises(ValueError,
                       match=r"policy\.W0 has shape \(1, 64\), its config needs exactly \(4, 64\)"):
        agents.load_learner(str(path))


@pytest.mark.parametrize("kind,action_dim,action,match", [
    ("dmpo", 2, np.array([[5.0, 0.0]]), r"continuous actions must be in \[-1, 1\].*got \[5.0\]"),
    ("ddpg", 2, np.array([[0.0, -1.5]]), r"continuous actions must be in \[-1, 1\]"),
    ("dmpo", 2, np.array([[0.1, 0.2]]).T,
     r"action must have shape \(1, 2\) for 1 observations, got \(2, 1\)"),
    ("dmpo", 1, np.zeros((1, 2)),
     r"action must have shape \(2, 1\) for 2 observations \(or \(2,\)\), got \(1, 2\)"),
    ("dmpo", 2, np.array([[np.nan, 0.0]]), r"actions must be finite"),
    ("dmpo_discrete", 3, np.array([1.7]), r"discrete actions must be integers .*got \[1.7\]"),
    ("dmpo_discrete", (2, 3), np.array([[1, 2, 0]]), r"action must have shape \(1, 2\)"),
    ("dmpo_discrete", 3, np.array(["1"]), r"action must be real numbers"),
])
def test_observe_refuses_actions_it_used_to_coerce(kind, action_dim, action, match):
    learner = agents.make_learner(kind, 3, action_dim, seed=0)
    batch = 2 if (kind, action_dim) == ("dmpo", 1) else 1
    obs = np.zeros((batch, 3))
    with pytest.raises(ValueError, match=match):
        learner.observe(obs, action, np.zeros(batch), np.zeros(batch), obs)
    assert learner.replay.size == 0


def test_observe_takes_what_act_and_the_training_loops_pass():
    """act's own output (clipped to [-1, 1] after exploration noise), (B,) for one dimension or head, and
    integral floats for discrete actions are stored as they are."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 3))
    for kind, action_dim in (("ddpg", 2), ("d4pg", 1), ("dmpo", 2), ("dmpo_discrete", (2, 3)),
                             ("dmpo_discrete", 4)):
        learner = agents.make_learner(kind, 3, action_dim, seed=0, sigma=5.0)   # noise far outside [-1, 1]
        action = learner.act(obs, explore=True)
        learner.observe(obs, action, np.zeros(64), np.zeros(64), obs)
        np.testing.assert_array_equal(learner.replay.action[:64], action.reshape(64, -1))
    discrete = agents.make_learner("dmpo_discrete", 3, (2, 3), seed=0)
    discrete.observe(obs[:2], np.array([[1.0, 2.0], [0.0, 0.0]]), np.zeros(2), np.zeros(2), obs[:2])
    np.testing.assert_array_equal(discrete.replay.action[:2], [[1, 2], [0, 0]])


@pytest.mark.parametrize("seed", [-1, 2.5, True, "0", None])
def test_make_learner_refuses_a_bad_seed_naming_it(seed):
    with pytest.raises(ValueError,
                       match=rf"seed must be an integer >= 0, got {__import__('re').escape(repr(seed))}"):
        agents.make_learner("dmpo", 3, 2, seed=seed)
    assert agents.make_learner("dmpo", 3, 2, seed=np.int64(3)).rng.integers(100) == \
        agents.make_learner("dmpo", 3, 2, seed=3).rng.integers(100)


def test_speed_paths_equal_their_plain_forms():
    """The fast paths marked "# speed:" in agents.py against the plain forms they stand for."""
    x = np.random.default_rng(5).normal(size=(6, 9))
    np.testing.assert_allclose(agents._mean_last(x), x.mean(axis=-1, keepdims=True), rtol=1e-12, atol=1e-15)
    # discrete_critic_loss's row grouping: the whole head, then the taken joint action's K logits per row
    learner = agents.make_learner("dmpo_discrete", 3, (2, 3), seed=1)
    rng = np.random.default_rng(6)
    obs = rng.normal(size=(16, 3)).astype(learner.dtype)
    action = np.stack([rng.integers(0, 2, 16), rng.integers(0, 3, 16)], axis=1)
    target = agents.softmax(rng.normal(size=(16, learner.config.num_atoms)))
    loss = learner.discrete_critic_loss(obs, action, target)[0]
    joint = np.ravel_multi_index(tuple(action.T), (2, 3))
    every = learner.critic.forward(obs)[0].reshape(16, 6, -1)
    plain = agents.categorical_cross_entropy(every[np.arange(16), joint], target)[0]
    np.testing.assert_allclose(loss, plain, rtol=1e-5)


def test_bench_projects_a_grid_trainings_core_seconds_only_when_asked(capsys, monkeypatch):
    import bench
    assert not any(name.startswith("train_200k") for name in bench.FIGURES)       # not in the default run
    assert {"train_200k_core_s_sac", "train_200k_core_s_sac_x8_w64"} <= set(bench.GRID_FIGURES)
    monkeypatch.setattr(bench, "TRAIN_ROUNDS", 2)                                   # a round of updates
    assert bench.main(["--only", "train_200k_core_s_sac_x4_w64", "--repeats", "1"]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["name"] == "train_200k_core_s_sac_x4_w64" and line["unit"] == "core-s" and line["value"] > 0
