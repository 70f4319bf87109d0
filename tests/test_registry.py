"""The registry (registry.py): a new entry changes no other agent's names, its comparisons and group come from
its entry, its public functions refuse bad arguments by name; one home for each fact it holds."""
import ast
import dataclasses
import os
import re
import shutil
import subprocess
import sys

import pytest

import figures
import files
import hvac_hrl
import registry
import reproduce
import sim

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(num_envs=1, updates_per_step=1.0, hla_updates_per_step=1.0,
            learner_overrides=dict(critic_hidden=(8,), policy_hidden=(8,), batch_size=16, min_replay=16),
            hla_learner_overrides=dict(critic_hidden=(8,), policy_hidden=(8,), batch_size=16, min_replay=16))


def _every_key(profile: str = "quick") -> dict:
    """{(agent, part, seed): training key} of every learned agent, and {name: evaluation key} of every agent,
    as reproduce.py names them for ``profile`` on the paper's task."""
    runs = reproduce.plan_runs(registry.PROFILES[profile], learned=registry.learned_agents())
    task, seeds = reproduce.Task(), reproduce._eval_seeds(registry.PROFILES[profile])
    code = reproduce.LOADED_CODE["evaluation"]
    evaluation = {name: files.digest({"name": name, "seeds": seeds, "sim": task.configs(), "code": code})
                  for name in [r.key for r in runs] + list(registry.fixed_agents())}
    return {(r.agent, r.part, r.seed): r.key for r in runs}, evaluation


def test_registering_an_agent_changes_no_other_agents_training_or_evaluation(monkeypatch):
    before = _every_key()
    configs = {a: hvac_hrl.training_config(a, "quick")[0] for a in registry.learned_agents()}
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))            # undone after the test
    registry.register("throwaway", "two-level", "Throwaway", "#123456", preset="dmpo",
                      hla_preset="dmpo_discrete", step_goal=True, config={"step_goals": (6, 48)},
                      compared_with=("hrl",))
    after = _every_key()
    new = {k: v for k, v in after[0].items() if k[0] == "throwaway"}
    assert len(new) == 2 * registry.PROFILES["quick"].train_seeds                # both parts: trained alone
    assert {k: v for k, v in after[0].items() if k[0] != "throwaway"} == before[0]
    assert {k: v for k, v in after[1].items() if not k.startswith("throwaway_")} == before[1]
    assert {a: hvac_hrl.training_config(a, "quick")[0] for a in configs} == configs
    # its group is the default, "other": no default run trains it; its comparison is in the run's results
    assert "throwaway" not in registry.learned_agents("main")
    assert "throwaway" in registry.learned_agents("other")
    assert ("throwaway", "hrl") in registry.return_pairs()
    assert ("throwaway", "hrl") in reproduce._return_pairs()


def test_a_register_call_in_the_source_moves_neither_code_hash(tmp_path):
    """The training and the evaluation code hashes leave the register(...) calls out (what of an entry shapes
    a training is in its key), so one more entry in registry.py re-keys no other agent."""
    names = registry.TRAINING_CODE + reproduce.EVALUATION_CODE
    for name in set(names):
        shutil.copy(os.path.join(ROOT, name), tmp_path / name)
    hashes = lambda: (files.code_hash(registry.TRAINING_CODE, str(tmp_path), registry.TRAINING_CODE_SKIPS),
                      files.code_hash(reproduce.EVALUATION_CODE, str(tmp_path), registry.TRAINING_CODE_SKIPS))
    before = hashes()
    assert before == (reproduce.LOADED_CODE["training"], reproduce.LOADED_CODE["evaluation"])
    with open(tmp_path / "registry.py", "a") as f:
        f.write('\nregister("marl2h", "two-level", "MARL, 2 h", "#000000", preset="dmpo", '
                'hla_preset="dmpo_discrete", config={"marl_period": 24}, compared_with=("marl",))\n')
    assert hashes() == before
    with open(tmp_path / "registry.py", "a") as f:
        f.write("\nLIMITED_LEARNER = {}\n")                 # code outside a register call: a new hash
    assert hashes()[0] != before[0] and hashes()[1] != before[1]


def test_groups_are_declared_and_every_entry_is_in_one():
    assert {s.group for s in registry.REGISTRY.values()} <= set(registry.GROUPS)
    assert registry.learned_agents("main") == ("dmpo", "ddpg", "d4pg", "marl", "hrl")
    assert all(registry.spec(a).compared_with == ("marl", "hrl") for a in registry.learned_agents("ablation"))
    with pytest.raises(ValueError, match=r"register: group must be one of \('main', 'ablation', 'grid', "):
        registry.register("bad", "flat", "Bad", "#000000", preset="dmpo", group="extras")
    with pytest.raises(ValueError, match="register: compared_with must be a tuple of other agents' names"):
        registry.register("bad", "flat", "Bad", "#000000", preset="dmpo", compared_with="hrl")
    assert "bad" not in registry.REGISTRY
    with pytest.raises(ValueError, match="declare_group: name must be an identifier other than 'all', got"):
        registry.declare_group("all", "every agent")
    assert "all" not in registry.GROUPS


def test_the_public_boundary_names_the_bad_argument_and_the_allowed_values():
    with pytest.raises(ValueError, match=r"profile must be one of \('default', 'quick', 'paper'\), got None"):
        hvac_hrl.training_config("hrl", profile=None)
    with pytest.raises(ValueError, match=r"part must be one of \('main', 'limited'\), got 'middle'"):
        hvac_hrl.training_config("hrl", part="middle")
    with pytest.raises(ValueError, match=r"agent must be one of \('dmpo', .*\), got 'nonsense'"):
        hvac_hrl.training_config("nonsense")
    with pytest.raises(ValueError, match=r"group must be one of \('main', 'ablation', 'grid', 'other'\)"):
        registry.learned_agents("nonsense")
    with pytest.raises(ValueError, match="config must be an AgentConfig .* got {'num_envs': 1}"):
        hvac_hrl.train("hrl", 144, config={"num_envs": 1})
    with pytest.raises(ValueError, match="agent must be one of .* got 'hbp'"):
        hvac_hrl.train("hbp", 144)                                 # a fixed agent learns nothing
    with pytest.raises(ValueError, match=r"n_chillers must be .*6"):
        hvac_hrl.enable_patterns(30)                               # was: 2^30 rows, a hang
    assert hvac_hrl.enable_patterns(2).tolist() == [[False, False], [True, False], [False, True],
                                                    [True, True]]


def test_a_variants_checkpoint_loads_with_nothing_imported_first(tmp_path):
    """hvac_hrl.load_controller in a fresh process that imports hvac_hrl alone: the variants are registry
    entries, so a variant's checkpoint needs no other import."""
    config = hvac_hrl.default_config("hrl_goals12", **TINY)
    controller, log = hvac_hrl.train("hrl_goals12", 144, config=config, progress=False)
    key = "hrl_goals12_main_seed0_test"
    hvac_hrl.save_training(controller, log, str(tmp_path), key)
    checkpoint = registry.training_files(str(tmp_path), key)[0]
    code = (f"import hvac_hrl; c = hvac_hrl.load_controller({checkpoint!r}, {key!r}); "
            "print(c.config.agent, c.options.goals.tolist())")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["hrl_goals12", "[12,", "24,", "48]"]


def test_is_trained_checks_both_files_under_their_key_without_building_a_learner(tmp_path, monkeypatch):
    config = hvac_hrl.default_config("dmpo", **TINY)
    key = "dmpo_main_seed0_test"
    assert not registry.is_trained(str(tmp_path), key)                               # nothing saved yet
    hvac_hrl.save_training(*hvac_hrl.train("dmpo", 144, config=config, progress=False), str(tmp_path), key)
    monkeypatch.setattr(hvac_hrl.agents, "Learner", None)       # building a learner would fail from here on
    assert registry.is_trained(str(tmp_path), key, hvac_hrl.check_log)
    with pytest.raises(files.StaleFile, match="another key"):
        os.rename(registry.training_files(str(tmp_path), key)[1], tmp_path / "other_log.json")
        files.write_keyed_json(registry.training_files(str(tmp_path), key)[1], "other", {"x": 1})
        registry.is_trained(str(tmp_path), key)
    assert registry.training_files("out", key) == (os.path.join("out", key + ".npz"),
                                                   os.path.join("out", key + "_log.json"))


def test_one_rounding_rule_and_one_episode_length():
    assert registry.EPISODE_STEPS == sim.ScenarioConfig().episode_steps == 144
    assert [registry.trained_steps(s, 8) for s in (1, 1152, 1153)] == [1152, 1152, 2304]
    config = hvac_hrl.default_config("ddpg", **TINY)
    log = hvac_hrl.train("ddpg", 145, config=config, progress=False)[1]
    assert log["total_env_steps"] == registry.trained_steps(145, 1) == 288


def test_the_methods_code_never_looks_an_agent_up_by_name():
    """hvac_hrl reads an agent's registry entry at one place, when its AgentConfig is built (and its command
    line lists the agents); the loops, options, controllers and checkpoints read the config."""
    tree = ast.parse(open(os.path.join(ROOT, "hvac_hrl.py"), encoding="utf-8").read())
    where = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            for inner in ast.walk(node):
                if isinstance(inner, ast.Attribute) and isinstance(inner.value, ast.Name) \
                        and inner.value.id == "registry" and inner.attr in ("spec", "REGISTRY"):
                    where.append(node.name)
    assert sorted(set(where)) == ["AgentConfig", "__post_init__", "_agent_help"]


def test_the_variants_hla_terms_are_the_task_rewards_terms():
    assert registry.TASK_TERMS == hvac_hrl.TASK_TERMS
    assert hvac_hrl.default_config("hrl_paid_task").hla_terms == hvac_hrl.TASK_TERMS


def test_gym_env_parses_rewards_with_sim_alone():
    tree = ast.parse(open(os.path.join(ROOT, "gym_env.py"), encoding="utf-8").read())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "hvac_hrl" not in imported and "sim" in imported
    assert not hasattr(hvac_hrl, "reward_overrides")
    assert sim.reward_overrides(["alpha_h=10"]) == {"alpha_h": 10.0}


def test_the_readme_counts_the_figures_of_figures_FIGURES():
    n = len(figures.FIGURES)
    assert list(figures.FIGURES) == [f"fig{i}" for i in range(1, n + 1)]
    texts = {"README.md": open(os.path.join(ROOT, "README.md"), encoding="utf-8").read(),
             "reproduce.py": reproduce.__doc__, "figures.py": figures.__doc__}
    counted = [(where, int(m.group(1))) for where, text in texts.items()
               for m in re.finditer(r"(?:Figs\. 1-|fig1\.\.fig)(\d+)", text) if int(m.group(1)) != 9]
    assert len(counted) >= 3 and all(count == n for _, count in counted), counted


def test_profiles_round_trip_and_name_their_part():
    quick = registry.PROFILES["quick"]
    assert registry.Profile(**dataclasses.asdict(quick)) == quick
    assert quick.budget("limited")[0] == quick.steps                   # limited_steps None: the main's
    assert registry.PROFILES["default"].budget("limited")[:2] == (registry.LIMITED_STEPS, 8)
