"""The variants of HRL that the diagnosis of its short cycles trains (README, "Why HRL short-cycles").

Each is the paper's HRL (hvac_hrl's "hrl" entry: DMPO for the LLA, discrete MPO for the HLA, a learned step
goal) with one thing changed, named for it, one ``hvac_hrl.register`` call each. They are in group
"ablation": ``reproduce.py`` trains them only when ``--agents`` names them (``--agents ablation`` names them
all). Importing this module registers them (reproduce.py and hvac_hrl.py's command line do). The letters
are those of the diagnosis's hypotheses:

    a  the goal set: without its short goals
    b  the HLA's SMDP target and horizon cut: its policy loss at the horizon states too (ACME's choice)
    c  what the HLA is paid: R(t), the temperature term included, instead of the paper's R_HLA
    d  exploration and trust region: ACME's categorical MPO duals and bound instead of ours
    e  the LLA across option boundaries: without the goal inputs; n-step transitions cut at decisions
    f  the HLA's update ratio: per transition it stores (ACME's samples per insert) instead of per step

Their registry entries carry no measured time: reproduce.py prints their estimate from the profile.
"""
from __future__ import annotations

import hvac_hrl

HRL = dict(family="two-level", preset="dmpo", hla_preset="dmpo_discrete", step_goal=True, group="ablation")

# ACME's categorical MPO (acme/agents/jax/mpo, CategoricalPolicyLossConfig): log-temperature and log-alpha
# parameters start at 3 and the KL bound is 0.0025 (ours: 10, 10 and 0.01; docs/DEVIATIONS.md, deviation 18).
ACME_CATEGORICAL_DUALS = {"init_temperature_param": 3.0, "init_alpha_mean_param": 3.0,
                          "epsilon_policy": 0.0025}
ACME_SAMPLES_PER_INSERT = 32.0       # ACME's samples per insert (its MPO and D4PG configs)

for name, label, color, description, changes in (
        ("hrl_goals12", "HRL, goals 1-4 h", "#17becf",
         "(a) HRL with step goals 12, 24, 48 (1, 2, 4 h): no goal shorter than MARL's hour",
         {"config": {"step_goals": (12, 24, 48)}}),
        ("hrl_goals6", "HRL, goals 30 min-4 h", "#9edae5",
         "(a) HRL with step goals 6, 12, 24, 48 (30 min .. 4 h)",
         {"config": {"step_goals": (6, 12, 24, 48)}}),
        ("hrl_policy_at_horizon", "HRL, policy at horizon", "#bcbd22",
         "(b) HRL whose HLA applies its policy loss at horizon states too (policy_on_terminal=True, ACME's)",
         {"hla_learner": {"policy_on_terminal": True}}),
        ("hrl_paid_task", "HRL, HLA paid R(t)", "#d62728",
         "(c) HRL whose HLA is paid the task reward R(t), temperature term included",
         {"config": {"hla_terms": hvac_hrl.TASK_TERMS}}),
        ("hrl_acme_duals", "HRL, ACME's HLA duals", "#e377c2",
         "(d) HRL whose HLA starts its duals and bounds its KL as ACME's categorical MPO does",
         {"hla_learner": ACME_CATEGORICAL_DUALS}),
        ("hrl_lla_no_goal", "HRL, LLA blind to goal", "#aec7e8",
         "(e) HRL whose LLA does not observe the step goal and the steps left",
         {"config": {"lla_goal_inputs": False}}),
        ("hrl_lla_cut", "HRL, LLA cut at decisions", "#c5b0d5",
         "(e) HRL whose LLA's n-step transitions stop at the HLA's next decision",
         {"config": {"lla_cut_at_decisions": True}}),
        ("hrl_hla_per_insert", "HRL, HLA updates per insert", "#ffbb78",
         f"(f) HRL whose HLA updates {ACME_SAMPLES_PER_INSERT:g} samples per transition it stores",
         {"config": {"hla_samples_per_insert": ACME_SAMPLES_PER_INSERT}}),
        # Two of the fixes the single changes found, together (README, "Why HRL short-cycles"):
        ("hrl_paid_goals12", "HRL, paid R(t), goals 1-4 h", "#8b0000",
         "(a + c) HRL with step goals 12, 24, 48 whose HLA is paid R(t)",
         {"config": {"step_goals": (12, 24, 48), "hla_terms": hvac_hrl.TASK_TERMS}}),
        ("hrl_goals12_updates4", "HRL, goals 1-4 h, 4 HLA updates", "#006d77",
         "(a + f) HRL with step goals 12, 24, 48 whose HLA updates 4 times a step, as the LLA does",
         {"config": {"step_goals": (12, 24, 48), "hla_updates_per_step": 4.0}}),
):
    hvac_hrl.register(name, label=label, color=color, description=description, **HRL, **changes)
