"""Every figure of a run, in one registry, :data:`FIGURES`: the paper's Figs. 1-9, then ours (what the reward
prefers, the tasks side by side, inside HRL, the variants of HRL, return against the training budget in
core-seconds and in env steps).

A figure is one :class:`FigureSpec`: its name (``reproduce.py --only``), its file and how it is drawn from a
:class:`FigureInputs` (everything a figure may read: the task, results.json's content, training logs,
evaluations). A new figure is one function and one entry. Figures are drawn on matplotlib's object API
(``Figure``, no global state) and saved atomically (files.atomic_write).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Patch, Rectangle
from tqdm import tqdm

import baselines
import claims
import files
import hvac_hrl
import registry
import reports
import results_json
import sim

EPISODE_STEPS = registry.EPISODE_STEPS                       # 144 five-minute steps (paper §5.2: 12 hours)
_label = registry.label                                      # how tables and figures name an agent
STEP_MIN = sim.PlantConfig().step_s / 60.0                   # 5 minutes a step (paper §3.2)
LIMITED_STEPS = registry.LIMITED_STEPS                       # paper §5.5: 28 simulated days = 8,064 steps
PREFERENCE, EARLY_STEPS = claims.PREFERENCE, claims.EARLY_STEPS
FEW_HOURS_MIN = reports.FEW_HOURS_MIN


def _color(agent: str) -> str:
    """The colour figures draw an agent in (registry.REGISTRY; grey for a name it does not hold)."""
    return registry.REGISTRY[agent].color if agent in registry.REGISTRY else "#555555"


def _save(fig: Figure, path: str, layout: bool = True):
    if layout:
        fig.tight_layout()
    files.atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))


def _box(ax, xy, text, color, width=0.26, height=0.14):
    x, y = xy
    ax.add_patch(FancyBboxPatch((x - width / 2, y - height / 2), width, height, boxstyle="round,pad=0.02",
                                facecolor=color, edgecolor="black", linewidth=1.2))
    ax.text(x, y, text, ha="center", va="center", fontsize=10, wrap=True)


def _arrow(ax, start, end, text="", offset=(0.0, 0.03), style="-|>", rad=0.0):
    ax.add_patch(FancyArrowPatch(start, end, arrowstyle=style, mutation_scale=14, linewidth=1.4,
                                 connectionstyle=f"arc3,rad={rad}", color="black"))
    if text:
        ax.text((start[0] + end[0]) / 2 + offset[0], (start[1] + end[1]) / 2 + offset[1], text, ha="center",
                va="bottom", fontsize=8.5)


def figure1(path: str, task):
    """The agent-HVAC loop (paper Fig. 1)."""
    plant, reward = task.plant, task.reward
    fig = Figure(figsize=(8.5, 5))
    ax = fig.subplots()
    ax.set_axis_off()
    ax.set_xlim(-0.02, 1.02), ax.set_ylim(-0.02, 1.0)
    _box(ax, (0.17, 0.8), f"Agent\n(acts every {STEP_MIN:g} min)", "#d9ead3", width=0.28)
    _box(ax, (0.76, 0.8), f"Chillers 1..{plant.n_chillers}\n(on/off, setpoint "
         f"{plant.setpoint_min_f:g}-{plant.setpoint_max_f:g} °F)", "#cfe2f3", width=0.4)
    _box(ax, (0.76, 0.22), "AHU coil: cold water cools\nthe building air (supply\ntemperature, "
         f"{reward.constraint_low_f:g}-{reward.constraint_high_f:g} °F)", "#fce5cd", width=0.4, height=0.2)
    _box(ax, (0.17, 0.22), "Observation: temperatures,\npower, chiller states,\non-time, time of day",
         "#eeeeee", width=0.32, height=0.2)
    _arrow(ax, (0.32, 0.8), (0.555, 0.8), "action: enable flags\nand setpoints", offset=(0, 0.015))
    _arrow(ax, (0.7, 0.72), (0.7, 0.33), "chilled water", offset=(-0.07, 0.0))
    _arrow(ax, (0.84, 0.33), (0.84, 0.72), "warm water back\n(the building's heat)", offset=(0.085, 0.0))
    _arrow(ax, (0.555, 0.22), (0.34, 0.22), "state", offset=(0, 0.01))
    _arrow(ax, (0.17, 0.33), (0.17, 0.72), "observation,\nreward R(t)", offset=(-0.08, 0.0))
    _arrow(ax, (0.76, -0.01), (0.76, 0.115), "")
    ax.text(0.79, 0.02, "building load: occupants\n(load inlet velocity), weather", fontsize=8.5, va="bottom")
    ax.set_title("Fig. 1: agents set chiller enable states and setpoints; chillers chill the water\n"
                 "that cools the building air", fontsize=11)
    _save(fig, path)


def figure2(path: str):
    """The HRL loop (paper Fig. 2)."""
    goals = hvac_hrl.STEP_GOALS
    fig = Figure(figsize=(8, 4.6))
    ax = fig.subplots()
    ax.set_axis_off()
    ax.set_xlim(0, 1), ax.set_ylim(0, 1)
    _box(ax, (0.2, 0.78), "High-level agent (HLA)\nDMPO, discrete", "#d9ead3", width=0.32, height=0.16)
    _box(ax, (0.2, 0.3), "Low-level agent (LLA)\nDMPO", "#d9ead3", width=0.32, height=0.16)
    _box(ax, (0.78, 0.54), f"Chiller plant\n(env, {STEP_MIN:g}-min steps)", "#cfe2f3", width=0.3, height=0.18)
    _arrow(ax, (0.2, 0.69), (0.2, 0.39), f"pattern + step goal k\n(k = {min(goals) * STEP_MIN:g} min .. "
           f"{max(goals) * STEP_MIN / 60:g} h)", offset=(0.14, -0.04))
    _arrow(ax, (0.37, 0.8), (0.66, 0.6), "chiller enable pattern", offset=(0.02, 0.02))
    _arrow(ax, (0.37, 0.3), (0.66, 0.48), "setpoints, k steps", offset=(0.04, -0.08))
    _arrow(ax, (0.7, 0.44), (0.36, 0.24), "", rad=-0.2)
    ax.text(0.55, 0.13, "obs + R_LLA = power + temperature terms, every step", fontsize=8.5, ha="center")
    _arrow(ax, (0.7, 0.64), (0.36, 0.86), "", rad=0.2)
    ax.text(0.55, 0.93, "obs + R_HLA = balance + on/off + power terms, summed over the k steps", fontsize=8.5,
            ha="center")
    ax.set_title("Fig. 2: the HLA picks chillers and a step goal, then invokes the LLA for k steps",
                 fontsize=11)
    _save(fig, path)


FIG3_SHOWN_FROM = 0.2       # Fig. 3's y range is set by the last 80 % of each training (issue 36): the
                            # first episodes' returns (-10,000 to -30,000) would squeeze the final ones
                            # (3,400-4,000 on the paper task) into one band
FIG3_MARGIN = 0.05          # ... plus this share of that range above and below


def figure3(path: str, logs: dict):
    """Episode return against env steps during training, mean and range over training seeds (paper Fig. 3).
    The y range is that of the last (1 - FIG3_SHOWN_FROM) of each training, so that the final returns can be
    told apart; the first episodes may leave the axes (the label says so)."""
    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.subplots()
    shown = []         # the values of the later part of each training, which set the y range
    # every learned agent trained (not the variants)
    for agent in (a for a in _shown(logs) if logs.get(a)):
        curves = logs[agent]
        steps = np.array(curves[0]["env_steps"])
        returns = np.array([c["episode_return"] for c in curves])
        ax.plot(steps, returns.mean(axis=0), color=_color(agent),
                label=f"{_label(agent)} ({len(curves)} seeds)")
        if len(curves) > 1:
            ax.fill_between(steps, returns.min(axis=0), returns.max(axis=0), color=_color(agent), alpha=0.2)
        later = steps >= FIG3_SHOWN_FROM * steps[-1]
        shown += [returns[:, later].min(), returns[:, later].max()] if later.any() else []
    if shown and np.all(np.isfinite(shown)):
        low, high = min(shown), max(shown)
        margin = FIG3_MARGIN * (high - low) or 1.0
        ax.set_ylim(low - margin, high + margin)
    ax.axvline(EARLY_STEPS, color="grey", linestyle=":", linewidth=1)
    ax.text(EARLY_STEPS, ax.get_ylim()[0], f" {EARLY_STEPS // 1000}k steps", color="grey", fontsize=8,
            va="bottom")
    ax.set_xlabel(f"env steps ({STEP_MIN:g}-minute building-steps)")
    ax.set_ylabel(f"episode return (task reward R, 12 h)\ny range: the last {1 - FIG3_SHOWN_FROM:.0%} of "
                  "training; earlier episodes may lie below", fontsize=9)
    ax.set_title("Fig. 3: training episode return (mean; band = range over training seeds)\nexploring, on "
                 "training scenarios (Fig. 15: greedy, on the evaluation scenarios)", fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, path)


def _episode(evals: dict, agent: str, index: int = 0) -> dict:
    return {k: v[index] for k, v in evals[agent]["traces"].items()}


def _hours(T: int) -> np.ndarray:
    """The end of each step of an episode, in hours."""
    return (np.arange(T) + 1) * STEP_MIN / 60.0


def _shown(evals: dict) -> list:
    """The agents of ``evals`` in display order (registry.REGISTRY), but the variants of the HRL diagnosis
    (group "ablation": Fig. 13 and the ablation table show them)."""
    return [a for a in registry.display_order() if a in evals and registry.spec(a).group != "ablation"]


def figure4(path: str, evals: dict):
    """Per-step rewards in one evaluation episode (paper Fig. 4)."""
    fig = Figure(figsize=(11, 7))
    axes = fig.subplots(2, 2, sharex=True)
    panels = (("task reward R(t)", lambda e: e["reward"]),
              ("temperature reward  -alpha_c c^lambda_c", lambda e: e["reward_temperature"]),
              ("power reward  alpha_p p^lambda_p", lambda e: e["reward_power"]),
              ("balance reward  alpha_h h^lambda_h - alpha_o 1(n_e != n_d)",
               lambda e: e["reward_balance"] + e["reward_onoff"]))
    for ax, (title, value) in zip(axes.ravel(), panels):
        for agent in _shown(evals):
            e = _episode(evals, agent)
            ax.plot(_hours(len(e["reward"])), value(e), color=_color(agent), label=_label(agent),
                    linewidth=1.1)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("reward per 5-min step")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time in episode (h)")
    axes[0, 1].set_yscale("symlog", linthresh=1.0)
    axes[0, 0].set_yscale("symlog", linthresh=10.0)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8.5, frameon=False)
    fig.suptitle(f"Fig. 4: rewards in one evaluation episode (scenario seed {evals['hbp']['seeds'][0]}; "
                 "symlog scales on top)")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    _save(fig, path, layout=False)


def figure_chiller(path: str, evals: dict, chiller: int):
    """Chiller on/off states over one episode, a panel per agent (paper Figs. 5 and 6); a plant without that
    chiller (--chillers 1 has no chiller 2) gets a figure that says so."""
    shown = _shown(evals)
    chillers = evals[shown[0]]["traces"]["enabled"].shape[-1] if shown else 0
    if chiller >= chillers:
        fig = Figure(figsize=(11, 2.5))
        ax = fig.subplots()
        ax.set_axis_off()
        plural = "s" * (chillers != 1)
        ax.text(0.5, 0.5, f"this plant has {chillers} chiller{plural}: no chiller {chiller + 1}", ha="center",
                va="center", fontsize=12)
        fig.suptitle(f"Fig. {5 + chiller}: chiller {chiller + 1} on/off states in one evaluation episode")
        _save(fig, path)
        return
    rows = -(-len(shown) // 2)                              # two panels a row, as many rows as agents need
    fig = Figure(figsize=(11, 2.5 * rows))
    axes = fig.subplots(rows, 2, sharex=True, sharey=True, squeeze=False)
    for ax in axes.ravel()[len(shown):]:
        ax.set_axis_off()
    for ax, agent in zip(axes.ravel(), shown):
        e = _episode(evals, agent)
        on = e["enabled"][:, chiller].astype(float)
        ax.step(_hours(len(on)), on, where="post", color=_color(agent), linewidth=1.3)
        ax.fill_between(_hours(len(on)), on, step="post", color=_color(agent), alpha=0.25)
        starts = int(baselines.starts_per_chiller(evals[agent]["traces"])[0, chiller])
        ax.set_title(f"{_label(agent)}: {starts} start{'s' * (starts != 1)}", fontsize=10)
        ax.set_yticks([0, 1], ["off", "on"])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time in episode (h)")
    fig.suptitle(f"Fig. {5 + chiller}: chiller {chiller + 1} on/off states in one evaluation episode")
    _save(fig, path)


def _plot_traces(ax, evals: dict, key: str, linewidth: float):
    """One line per shown agent: trace ``key`` of its first evaluation episode against the hour (Figs. 7 and
    8)."""
    for agent in _shown(evals):
        e = _episode(evals, agent)
        ax.plot(_hours(len(e[key])), e[key], color=_color(agent), label=_label(agent), linewidth=linewidth)


def figure7(path: str, evals: dict, reward: sim.RewardConfig):
    """The constrained temperature in one evaluation episode (paper Fig. 7)."""
    fig = Figure(figsize=(10, 4.8))
    ax = fig.subplots()
    _plot_traces(ax, evals, "temperature_f", linewidth=1.2)
    for bound in (reward.constraint_low_f, reward.constraint_high_f):
        ax.axhline(bound, color="red", linestyle="--", linewidth=1.2)
    ax.axhspan(reward.band_low_f, reward.band_high_f, color="green", alpha=0.08,
               label=f"reward band {reward.band_low_f:g}-{reward.band_high_f:g} °F")
    ax.text(0.1, reward.constraint_high_f + 0.2, f"constraint {reward.constraint_high_f:g} °F", color="red",
            fontsize=8)
    ax.text(0.1, reward.constraint_low_f - 0.8, f"constraint {reward.constraint_low_f:g} °F", color="red",
            fontsize=8)
    ax.set_xlabel("time in episode (h)")
    ax.set_ylabel("AHU supply temperature (°F)")
    ax.set_title("Fig. 7: the constrained (AHU supply) temperature in one evaluation episode")
    ax.legend(fontsize=8, ncol=4, loc="upper right")
    ax.grid(alpha=0.3)
    _save(fig, path)


def figure8(path: str, evals: dict):
    """Plant power in one evaluation episode (paper Fig. 8)."""
    fig = Figure(figsize=(10, 4.8))
    ax = fig.subplots()
    _plot_traces(ax, evals, "power_kw", linewidth=1.1)
    ax.set_xlabel("time in episode (h)")
    ax.set_ylabel("plant electric power (kW, start-ups included)")
    ax.set_title("Fig. 8: plant power in one evaluation episode (spikes are chiller start-ups)")
    ax.legend(fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    _save(fig, path)



def figure9(path: str, results: results_json.Results):
    """The limited-data trade-off in 3-D (paper Fig. 9): violations, off time, power; the gold box."""
    fig = Figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    hbp_power = results.mean("hbp", "mean_power_kw", "limited")
    points = {agent: tuple(results.mean(agent, metric, "limited") for metric in
                           ("violation_steps", "avg_chiller_off_time_h", "mean_power_kw"))
              for agent in _shown(results.agents_in("limited"))}
    finite = np.array([p for p in points.values() if np.isfinite(p).all()])
    off_max = max(13.0, float(finite[:, 1].max()) * 1.05)
    v_max = max(5.0, float(finite[:, 0].max()) * 1.05)
    p_low, p_high = float(finite[:, 2].min()) * 0.95, float(finite[:, 2].max()) * 1.05
    for agent, (v, off, p) in points.items():
        off = off if np.isfinite(off) else off_max          # never off: drawn at the axis end
        ax.scatter(v, off, p, color=_color(agent), s=60, depthshade=False)
        ax.text(v, off, p, f"  {_label(agent)}", fontsize=8)
    box_v, box_off, box_p = (0.0, PREFERENCE["violations_max"]), (PREFERENCE["off_time_min_h"], off_max), \
        (p_low, hbp_power)
    for x in box_v:
        for y in box_off:
            ax.plot([x, x], [y, y], box_p, color="goldenrod", linewidth=1.5)
        for z in box_p:
            ax.plot([x, x], box_off, [z, z], color="goldenrod", linewidth=1.5)
    for y in box_off:
        for z in box_p:
            ax.plot(box_v, [y, y], [z, z], color="goldenrod", linewidth=1.5)
    ax.set_xlim(0, v_max), ax.set_ylim(0, off_max), ax.set_zlim(p_low, p_high)
    ax.set_xlabel("avg temperature violations\n(steps per episode)")
    ax.set_ylabel("avg chiller off time (h)")
    ax.set_zlabel(f"avg power per {STEP_MIN:g} min (kW)")
    ax.set_title(f"Fig. 9: agents trained on 28 days ({LIMITED_STEPS:,} steps); gold box: <= "
                 f"{PREFERENCE['violations_max']:g} violations,\n>= {PREFERENCE['off_time_min_h']:g} h off "
                 f"time, power below HBP's ({hbp_power:.0f} kW)", fontsize=10)
    _save(fig, path)


FEW_HOURS_MIN = (120.0, 360.0)   # "switches between chillers every few hours" (paper §5.3): 2-6 h, ours


def figure10(path: str, sensitivity: dict, alpha_h: float | None = None):
    """The reward's optimum against start-up physics and the balance weight (ours; no learning).

    Heat maps: the swap interval that maximises R(t) for a scripted one-chiller schedule, over start-up
    energy x soft-load duration, lockouts off and on; gold frames mark cells whose optimum lies in the
    paper's "every few hours". Right: the optimum against alpha_h, the few-hours band shaded.
    """
    fig = Figure(figsize=(15, 5.2), layout="constrained")
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 1.1]})
    energies, soft = sensitivity["startup_energies_kwh"], sensitivity["soft_loads_s"]
    periods = np.asarray(sensitivity["periods_min"], dtype=float)
    norm = matplotlib.colors.LogNorm(vmin=periods.min(), vmax=periods.max())
    grids = np.asarray(sensitivity["best_swap_min"], dtype=float)      # (energies, soft loads, lockouts)
    for ax, k, lockout in zip(axes[:2], range(grids.shape[2]), sensitivity["lockouts"]):
        best = grids[:, :, k]
        image = ax.imshow(best, origin="lower", cmap="viridis", norm=norm, aspect="auto")
        for i in range(best.shape[0]):
            for j in range(best.shape[1]):
                never = best[i, j] >= EPISODE_STEPS * STEP_MIN
                label = "n/a" if not np.isfinite(best[i, j]) else "never" if never else f"{best[i, j]:g}"
                ax.text(j, i, label, ha="center", va="center", fontsize=8,
                        color="white" if best[i, j] < np.sqrt(periods.min() * periods.max()) else "black")
                if FEW_HOURS_MIN[0] <= best[i, j] <= FEW_HOURS_MIN[1]:
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="gold",
                                           linewidth=2.5))
        ax.set_xticks(range(len(soft)), [f"{s / 60:g}" for s in soft])
        ax.set_yticks(range(len(energies)), [f"{e:g}" for e in energies])
        ax.set_xlabel("soft-load duration (min)")
        lock = sensitivity["lockout_s"]
        ax.set_title(f"best swap interval (min), lockouts {'on' if lockout else 'off'}" + (
            f"\n(start-to-start {lock['min_start_to_start_s'] / 60:g} min, stop-to-start "
            f"{lock['min_stop_to_start_s'] / 60:g} min)" if lockout else "\n(no anti-recycle timers)"),
            fontsize=10)
    axes[0].set_ylabel("start-up energy (kWh per start)")
    fig.colorbar(image, ax=axes[:2].tolist(), label="best swap interval (min)", shrink=0.9)
    ax = axes[2]
    alphas = np.asarray(sensitivity["alpha_h_values"], dtype=float)
    ax.plot(alphas, sensitivity["alpha_best_swap_min"], "o-", color="black")
    ax.axhspan(*FEW_HOURS_MIN, color="gold", alpha=0.3, label="paper: every few hours (2-6 h)")
    ax.axvline(sim.RewardConfig().alpha_h, color="grey", linestyle=":", label="paper's alpha_h = 30")
    if alpha_h is not None and alpha_h != sim.RewardConfig().alpha_h:      # the task's own weight
        ax.axvline(alpha_h, color="tab:red", linestyle="--", label=f"this task's alpha_h = {alpha_h:g}")
    ax.set_xscale("log"), ax.set_yscale("log")
    ax.set_xlabel("balance weight alpha_h")
    ax.set_title("best swap interval (min, log) against alpha_h\n(the run's plant)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    few = int(np.sum((grids >= FEW_HOURS_MIN[0]) & (grids <= FEW_HOURS_MIN[1])))
    fig.suptitle("Fig. 10 (ours): the swap interval that maximises R(t) for a scripted one-chiller schedule; "
                 "what start-up physics or balance weight would make 'every few hours' (2-6 h) the optimum?\n"
                 f"Heat maps: gold frames mark cells whose optimum is every few hours ({few} of {grids.size} "
                 "cells). Right: the gold band is every few hours.", fontsize=10.5)
    _save(fig, path, layout=False)



def _task_positions(tasks: list, apart: float = 0.06) -> np.ndarray:
    """Each task's x in Fig. 11, its value of swapping; tasks of (nearly) the same value, such as the paper
    task on both plants, side by side ``apart`` from each other so that neither hides the other."""
    x = np.array([t["results"].limits.swap_value for t in tasks], dtype=float)
    order = np.argsort(x, kind="stable")
    start = 0
    while start < len(order):
        end = start + 1
        while end < len(order) and x[order[end]] - x[order[end - 1]] < apart / 2:
            end += 1
        group = order[start:end]
        x[group] = x[group].mean() + apart * (np.arange(len(group)) - (len(group) - 1) / 2)
        start = end
    return x


def _plant(task: dict) -> str:
    return task["results"].task["plant_name"]


def figure11(path: str, tasks: list):
    """Fig. 11 (ours): each agent's task return as a fraction of the best found's, and its starts, against the
    task's value of swapping (the share of the best found's return that swapping earns), one point per task
    and agent, with 95% intervals (_figure11_agents). Lines join the tasks of one plant (dashed: a variant of
    HRL); the paper plant's points are hollow."""
    fig = Figure(figsize=(12, 5.5))
    ax_return, ax_starts = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    shown = _figure11_agents(tasks)
    x_task = _task_positions(tasks)
    width = 0.006 * max(len(shown) - 1, 1)
    for j, agent in enumerate(shown):
        nudge = width * (j / max(len(shown) - 1, 1) - 0.5)           # side by side at each task
        label = _label(agent)                                         # in the legend once
        for plant in dict.fromkeys(_plant(t) for t in tasks):
            xs, ratios, starts = [], [], []
            for x, t in zip(x_task, tasks):
                results = t["results"]
                if results.has(agent) and _plant(t) == plant:
                    xs.append(x + nudge)
                    ratios.append(reports.ratio(results.stats(agent, "task_return"),
                                                results.limits.best_found_return))
                    starts.append(results.interval(agent, "chiller_starts"))
            for ax, rows in ((ax_return, ratios), (ax_starts, starts)):
                rows = np.array(rows, dtype=float).reshape(-1, 3)
                ax.errorbar(xs, rows[:, 0], yerr=[rows[:, 0] - rows[:, 1], rows[:, 2] - rows[:, 0]],
                            fmt="o--" if _is_variant(agent) else "o-", color=_color(agent), capsize=3,
                            markersize=5, linewidth=1,
                            markerfacecolor="white" if plant == "paper" else _color(agent),
                            label=label if xs else None)
            label = None if xs else label
    _figure11_references(ax_return, ax_starts, tasks, x_task)
    fig.suptitle(f"Fig. 11 (ours): where does a second level help? {len(tasks)} task(s) along the value of "
                 "swapping; means with 95% bootstrap intervals over training seeds and evaluation episodes",
                 fontsize=10)
    _save(fig, path)


def _is_variant(agent: str) -> bool:
    return agent in registry.REGISTRY and registry.spec(agent).group == "ablation"


def _figure11_agents(tasks: list) -> list:
    """Fig. 11's agents: those the tasks' tables compare (reports.compared_agents: the learned agents and any
    --controller), of the variants of HRL (group ablation) only those trained on every task drawn."""
    shown = []
    for t in tasks:
        shown += [a for a in reports.compared_agents(t["results"]) if a not in shown]
    return [a for a in shown if not _is_variant(a) or all(t["results"].has(a) for t in tasks)]


def _figure11_references(ax_return, ax_starts, tasks: list, x_task):
    """Fig. 11's references (the best found, the bound, the best found's starts), axes and legends."""
    order = np.argsort(x_task)
    bounds = [t["results"].limits.best_over_bound for t in tasks]
    if all(b is not None for b in bounds):
        ax_return.plot(x_task[order], 1.0 / np.array(bounds)[order], "k:", marker="^",
                       label="upper bound (any controller)")
    ax_return.axhline(1.0, color="black", linestyle="--", linewidth=1, label="best found")
    best_starts = np.array([t["results"].limits.best_found_starts for t in tasks])
    ax_starts.plot(x_task[order], best_starts[order], "k*", markersize=10, label="best found")
    labels = [f"{t['name']} ({t['results'].limits.swap_value:.2f})" for t in tasks]
    for ax in (ax_return, ax_starts):
        ax.set_xlabel("value of swapping: 1 - never swapping's return / the best found's")
        ax.set_xticks(x_task, labels, fontsize=7, rotation=30, ha="right")
        ax.grid(alpha=0.3)
    ax_return.set_ylabel("task return / best found's (1 = the best found)")
    ax_starts.set_ylabel("chiller starts per episode (12 h)")
    ax_return.legend(fontsize=7, loc="best", title="hollow: paper plant", title_fontsize=7)
    ax_starts.legend(fontsize=7, loc="best")


# ---------------------------------------------------------------------------
# Fig. 12 (ours): inside HRL's high level (README, "Why HRL short-cycles")
# ---------------------------------------------------------------------------
PHASES = ("first third", "second third", "last third")     # of the training rounds


def _phases(rounds: list) -> list:
    """The rounds of a training split into PHASES (three near-equal runs of consecutive rounds; fewer if there
    are fewer than three rounds)."""
    return [list(part) for part in np.array_split(np.arange(len(rounds)), len(PHASES)) if len(part)]


def _goal_shares(ax, logs: list, goals: list):
    """(a) the share of decisions of each step goal, by phase of training, per seed."""
    colors = matplotlib.colormaps["viridis"](np.linspace(0.0, 0.9, len(goals)))
    width = 0.8 / len(PHASES)
    for s, log in enumerate(logs):
        rounds = log["hla"]["rounds"]
        for p, index in enumerate(_phases(rounds)):
            counts = np.sum([rounds[i]["goal_counts"] for i in index], axis=0).astype(float)
            shares = counts / max(counts.sum(), 1.0)
            x = s + (p - 1) * width
            ax.bar(x, shares, width * 0.9, bottom=np.concatenate([[0.0], np.cumsum(shares)[:-1]]),
                   color=colors)
    handles = [Patch(color=color, label=f"{g * STEP_MIN:g} min") for g, color in zip(goals, colors)]
    ax.set_xticks(range(len(logs)), [f"seed {s}\n(thirds)" for s in range(len(logs))], fontsize=8)
    ax.set_ylabel("share of the HLA's decisions")
    ax.set_title("(a) step goals chosen, by third of training", fontsize=10)
    ax.legend(handles=handles, fontsize=7, title="step goal", title_fontsize=7, ncol=2)


def _run_lengths(ax, logs: list, goals: list):
    """(b) the steps options actually ran against the step goal chosen (last third), and the horizon's cut."""
    for s, log in enumerate(logs):
        rounds = [log["hla"]["rounds"][i] for i in _phases(log["hla"]["rounds"])[-1]]
        counts = np.sum([r["goal_counts"] for r in rounds], axis=0).astype(float)
        ran = np.sum([r["run_steps"] for r in rounds], axis=0) / np.maximum(counts, 1.0)
        cut = sum(r["cut"] for r in rounds) / max(sum(r["transitions"] for r in rounds), 1)
        ax.plot(np.array(goals) * STEP_MIN, ran * STEP_MIN, "o-",
                label=f"seed {s}: {cut:.0%} cut by the horizon")
    top = max(goals) * STEP_MIN
    ax.plot([0, top], [0, top], "k:", linewidth=1, label="ran its whole goal")
    ax.set_xlabel("step goal chosen (min)")
    ax.set_ylabel("mean time the option ran (min)")
    ax.set_title("(b) option lengths run against chosen (last third)", fontsize=10)
    ax.legend(fontsize=7)


def _probe_values(ax, logs: list, goals: list):
    """(c) the HLA critic's value of each step goal (under its best pattern) at the probe states, last
    round."""
    styles = ("-", "--", ":")
    for s, log in enumerate(logs):
        q = np.asarray(log["hla"]["rounds"][-1]["q"], dtype=float)           # (probes, patterns x goals)
        for p, name in enumerate(log["hla"]["probes"]):
            best = q[p].reshape(-1, len(goals)).max(axis=0)                 # the best pattern for each goal
            ax.plot(np.array(goals) * STEP_MIN, best, styles[p % 3], marker="o", markersize=3,
                    color=f"C{s}", label=f"seed {s}, {name}" if s == 0 or p == 0 else None)
    ax.set_xscale("log")
    ax.set_xlabel("step goal (min, log)")
    ax.set_ylabel("Q(s, best pattern, goal) (reward units)")
    ax.set_title("(c) the critic's value of each goal at probe states", fontsize=10)
    ax.legend(fontsize=6, ncol=2)


def _exploration(ax, logs: list):
    """(d) the entropy of the goal head's policy and MPO's dual eta over training."""
    twin = ax.twinx()
    for s, log in enumerate(logs):
        steps = np.array(log["env_steps"])
        entropy = [r["entropy"][-1] if r["entropy"] else np.nan for r in log["hla"]["rounds"]]
        eta = [np.nan if r["eta"] is None else r["eta"] for r in log["hla"]["rounds"]]
        ax.plot(steps, entropy, color=f"C{s}", label=f"seed {s}")
        twin.plot(steps, eta, color=f"C{s}", linestyle="--")
    ax.set_xlabel("env steps")
    ax.set_ylabel("entropy of the goal head (nats; solid)")
    twin.set_ylabel("MPO's dual eta (dashed)")
    twin.set_yscale("log")
    ax.set_title("(d) exploration: the goal head's entropy and eta", fontsize=10)
    ax.legend(fontsize=7)


def _update_ratio(ax, logs: list):
    """(e) HLA updates per stored HLA transition, and the share of transitions closed by the horizon."""
    twin = ax.twinx()
    for s, log in enumerate(logs):
        steps = np.array(log["env_steps"])
        rounds = log["hla"]["rounds"]
        ratio = [r["updates"] / max(r["transitions"], 1) for r in rounds]
        horizon = [r["at_horizon"] / max(r["transitions"], 1) for r in rounds]
        ax.plot(steps, ratio, color=f"C{s}", label=f"seed {s}")
        twin.plot(steps, horizon, color=f"C{s}", linestyle="--")
    ax.set_xlabel("env steps")
    ax.set_ylabel("HLA updates per stored transition (solid)")
    twin.set_ylabel("share of transitions at the horizon (dashed)")
    ax.set_title("(e) how often the HLA learns from each transition", fontsize=10)
    ax.legend(fontsize=7)


def _violations_after_handovers(ax, seed_evals: list, reward):
    """(f) where the evaluation episodes' violations fall: minutes since the last change of the running
    chillers."""
    bins = np.arange(0, 12 * 60 + 1, 30)
    for s, evaluation in enumerate(seed_evals):
        traces = evaluation["traces"]
        enabled, temperature = np.asarray(traces["enabled"]), np.asarray(traces["temperature_f"])
        since = []
        for e in range(len(enabled)):
            changed = np.concatenate([[True], (enabled[e, 1:] != enabled[e, :-1]).any(axis=1)])
            last = np.maximum.accumulate(np.where(changed, np.arange(len(changed)), 0))
            outside = (temperature[e] > reward.constraint_high_f) | (temperature[e] < reward.constraint_low_f)
            since += list((np.arange(len(changed)) - last)[outside] * STEP_MIN)
        ax.hist(since, bins=bins, histtype="step", color=f"C{s}", linewidth=1.5,
                label=f"seed {s}: {len(since) / len(enabled):.1f} violation steps an episode")
    ax.set_xlabel("minutes since the last change of the running chillers")
    ax.set_ylabel("violation steps (all evaluation episodes)")
    ax.set_title("(f) where the violations fall", fontsize=10)
    ax.legend(fontsize=7)


def figure12(path: str, logs: dict, seed_evals: dict, reward, agent: str = "hrl"):
    """Fig. 12 (ours): inside a two-level agent's high level, from its training logs (hvac_hrl.HLADiagnostics)
    and the evaluations of every training seed."""
    fig = Figure(figsize=(16, 9.5))
    axes = fig.subplots(2, 3)
    runs = logs.get(agent) or []
    if not runs or "hla" not in runs[0]:
        for ax in axes.ravel():
            ax.set_axis_off()
        axes[0, 0].text(0.0, 0.5, f"{_label(agent)} was not trained in this run", fontsize=12)
        return _save(fig, path)
    goals = (runs[0]["hla"]["step_goals"] if registry.spec(agent).step_goal
             else [runs[0]["config"]["marl_period"]])
    _goal_shares(axes[0, 0], runs, goals)
    _run_lengths(axes[0, 1], runs, goals)
    _probe_values(axes[0, 2], runs, goals)
    _exploration(axes[1, 0], runs)
    _update_ratio(axes[1, 1], runs)
    _violations_after_handovers(axes[1, 2], seed_evals.get(agent, []), reward)
    fig.suptitle(f"Fig. 12 (ours): inside {_label(agent)}'s high level, one colour a training seed "
                 "(training logs; (f): its greedy evaluation episodes)", fontsize=11)
    _save(fig, path)


def figure13(path: str, results: results_json.Results):
    """Fig. 13 (ours): the variants of HRL (group ablation) beside HRL and MARL: return / best found, short
    cycles and violations with 95% intervals, and each training seed's return (the collapsed ones below
    half)."""
    shown = [a for a in ("marl", "hrl") + registry.learned_agents("ablation") if results.has(a)]
    fig = Figure(figsize=(15, 5.5))
    axes = fig.subplots(1, 3)
    if not any(results.has(a) for a in registry.learned_agents("ablation")):
        for ax in axes:
            ax.set_axis_off()
        axes[0].text(0.0, 0.5, "no variant of HRL was trained in this run (reproduce.py --agents ablation)")
        return _save(fig, path)
    best, y = results.limits.best_found_return, np.arange(len(shown))[::-1]
    for ax, (metric, title, scale) in zip(axes, (("task_return", "task return / best found", best),
                                                 ("short_cycles", "short cycles per episode", 1.0),
                                                 ("violation_steps", "violation steps per episode", 1.0))):
        for yy, agent in zip(y, shown):
            m, low, high = reports.ratio(results.stats(agent, metric), scale)
            ax.errorbar(m, yy, xerr=[[m - low], [high - m]], fmt="o", color=_color(agent), capsize=3)
            if metric == "task_return":
                seeds = [row["task_return"] / scale for row in results.per_seed(agent)]
                ax.scatter(seeds, [yy - 0.25] * len(seeds), s=12, color=_color(agent), alpha=0.6, marker="|")
        ax.set_yticks(y, [_label(a) for a in shown], fontsize=8)
        ax.set_xlabel(title)
        ax.grid(alpha=0.3)
    axes[0].axvline(1.0, color="black", linestyle="--", linewidth=1)
    axes[0].axvline(reports.COLLAPSED, color="tab:red", linestyle=":", linewidth=1,
                    label="half the best found")
    axes[0].legend(fontsize=7)
    axes[0].set_title("mean [95% interval]; ticks below: each training seed", fontsize=9)
    fig.suptitle("Fig. 13 (ours): the variants of HRL, each with one thing changed (registry.py), beside HRL "
                 "and MARL", fontsize=11)
    _save(fig, path)


DEFAULT_BUDGET = registry.trained_steps(registry.PROFILES["default"].steps,
                                        registry.PROFILES["default"].num_envs)   # 202,752: 44 rounds of 32


def _budget_axes(results: results_json.Results, title: str):
    """(figure, axes) of a budget curve (Figs. 14-15); the axes hold the bracket [best found, upper bound] as
    a band and the best found as a line. (figure, None) with the axes off and a line saying so for a run
    without a learned agent (so without a budget point)."""
    fig = Figure(figsize=(8, 5))
    ax = fig.subplots()
    if not results.budget:
        ax.set_axis_off()
        ax.text(0.0, 0.5, f"{title}: no budget point in this run's results (no learned agent, or\nresults "
                          "written by older code, which kept none for a run without snapshots)", fontsize=10)
        return fig, None
    upper = results.limits.best_over_bound
    ax.axhspan(1.0, 1.0 / upper if upper else 1.0, color="grey", alpha=0.2,
               label="[best found, upper bound]" if upper else None)
    ax.axhline(1.0, color="black", linestyle="--", linewidth=1, label="best found")
    scenarios = reports.VALIDATION_WORDS if results.validation else "evaluation scenarios"
    ax.set_ylabel(f"task return / best found ({scenarios})")
    ax.set_title(f"{title}, task {_task_label(results)}\n(greedy agents; mean, band = 95% interval over "
                 "training seeds and episodes)", fontsize=10)
    ax.set_xscale("log")
    ax.grid(alpha=0.3, which="both")
    return fig, ax


def _budget_agents(results: results_json.Results):
    """(agent, its points {env steps: point} in env-step order, its training seeds in words: "3 seeds", or
    "3 seeds, 1 to the end" when some diverged on the way (reproduce.split_diverged), "3 seeds, none to the
    end" when every one did, its last point a snapshot) of each agent with a budget curve, in display
    order."""
    for agent in (a for a in registry.display_order() if results.budget_points(a)):
        points = results.budget_points(agent)
        counts = [len(p["per_seed"]) for p in points.values()]
        ended = counts[-1] if list(points.values())[-1]["env_steps"] == results.profile.steps else 0
        words = f"{max(counts)} seed{'s' if max(counts) > 1 else ''}"
        yield agent, points, words + (f", {ended or 'none'} to the end" if ended < max(counts) else "")


GRID_MARKERS = {1: "o", 4: "s", 8: "^"}       # Fig. 14: a grid point's marker by its updates factor
FRONT_STYLES = {"flat": "-.", "two-level": ":"}               # Fig. 14: each family's front


def _front(points: list) -> tuple:
    """The upper-left front of (core-seconds, return) points: those that no cheaper point matches or beats,
    as (x, y) arrays ascending in x."""
    front = []
    for x, y in sorted(points, key=lambda p: (p[0], -p[1])):
        if not front or y > front[-1][1]:
            front.append((x, y))
    return tuple(np.array(v) for v in zip(*front)) if front else (np.array([]), np.array([]))


def figure14(path: str, results: results_json.Results):
    """Fig. 14 (ours; issue 34's cost curve): the greedy agents' task return / best found on the evaluation
    (or validation) scenarios against the core-seconds their training took (log axis; each budget point's
    core_seconds: the mean over training seeds of each snapshot's log wall_time_s, one process on one core),
    a line per agent through its snapshots (a run without snapshots: one point per agent): mean and 95%
    interval over training seeds and episodes as a band (a lone point's as a vertical bar), the range of the
    seeds' core-seconds as horizontal bars; the best-shot grid's points in their base agent's colour, the
    marker its updates per env step, hollow at width 256; each family's front (the best return reached for
    at most that many core-seconds) as a step line; the bracket [best found, upper bound] as a band."""
    fig, ax = _budget_axes(results, "Fig. 14 (ours): return against training core-seconds")
    fronts = {}
    for agent, by_steps, seeds in _budget_agents(results):
        points = list(by_steps.values())
        seconds = np.array([p["core_seconds"]["mean"] for p in points])
        ranges = np.array([[min(p["core_seconds"]["per_seed"]), max(p["core_seconds"]["per_seed"])]
                           for p in points])
        spread = np.clip([seconds - ranges[:, 0], ranges[:, 1] - seconds], 0.0, None)   # (2, points)
        _budget_line(ax, agent, seconds, points, seeds, xerr=spread)
        if agent in registry.REGISTRY:
            fronts.setdefault(registry.spec(agent).family, []).extend(
                zip(seconds, [p["over_best_found"]["mean"] for p in points]))
    if ax is not None:
        for family, style in FRONT_STYLES.items():
            x, y = _front(fronts.get(family, []))
            if len(x) > 1:
                ax.step(x, y, where="post", linestyle=style, color="#333333", linewidth=1.2,
                        label=f"{family} front")
        ax.set_xlabel("training core-seconds (s on one core, mean over training seeds; bars: their range; "
                      "log scale)")
        return _budget_legend(fig, ax, path)
    _save(fig, path)


def _budget_line(ax, agent: str, x, points: list, seeds: str, **bars):
    """One agent of a budget figure: its points' mean return / best found at ``x``, through a line with the
    95% interval as a band (a lone point's as a vertical bar); a grid point's marker by its updates factor,
    hollow at width 256; ``bars``: errorbar's xerr."""
    mean, low, high = (np.array([p["over_best_found"][k] for p in points])
                       for k in ("mean", "ci_low", "ci_high"))
    lone = dict(yerr=np.clip([mean - low, high - mean], 0.0, None)) if len(points) == 1 else {}
    grid = registry.grid_point(agent)
    hollow = dict(markerfacecolor="white") if grid and grid[2] != 64 else {}
    ax.errorbar(x, mean, fmt=f"{GRID_MARKERS[grid[1]] if grid else 'o'}-", color=_color(agent), capsize=2,
                elinewidth=0.8, label=f"{_label(agent)} ({seeds})", **hollow, **lone, **bars)
    if not lone:
        ax.fill_between(x, low, high, color=_color(agent), alpha=0.2)


def _budget_legend(fig, ax, path: str):
    """Save a budget figure with its legend: in the axes, or beside them in a wider figure when the
    best-shot grid's many agents are drawn (two columns past 24)."""
    labels = len(ax.get_legend_handles_labels()[1])
    if labels <= 10:
        ax.legend(fontsize=8)
        return _save(fig, path)
    fig.set_size_inches(14 if labels <= 24 else 18, 6.5)
    fig.legend(*ax.get_legend_handles_labels(), loc="center right", fontsize=7, ncol=1 if labels <= 24 else 2)
    fig.tight_layout(rect=(0.0, 0.0, 0.6, 1.0))
    _save(fig, path, layout=False)


def figure15(path: str, results: results_json.Results):
    """Fig. 15 (ours; issue 36's budget curve): the greedy agents' task return / best found on the evaluation
    scenarios against the env steps they were trained for (log axis, the steps really trained), from each
    training's snapshots (Results.budget): mean and 95% interval over training seeds and episodes, the
    bracket [best found, upper bound] as a band, the default profile's budget marked."""
    fig, ax = _budget_axes(results, "Fig. 15 (ours): return against training env steps")
    steps = [DEFAULT_BUDGET]
    for agent, by_steps, seeds in _budget_agents(results):
        _budget_line(ax, agent, np.array(list(by_steps), dtype=float), list(by_steps.values()), seeds)
        steps += list(by_steps)
    if ax is not None:
        ax.set_xlim(min(steps) / 1.5, max(steps) * 1.5)     # set: one budget alone leaves it no width
        ax.axvline(DEFAULT_BUDGET, color="grey", linestyle=":", linewidth=1)
        ax.text(DEFAULT_BUDGET, ax.get_ylim()[0], f" default profile, {DEFAULT_BUDGET:,} steps", color="grey",
                fontsize=8, va="bottom", rotation=90)
        ax.set_xlabel(f"env steps trained ({STEP_MIN:g}-minute building-steps, log scale)")
        return _budget_legend(fig, ax, path)
    _save(fig, path)


def _task_label(results: results_json.Results) -> str:
    """The run's plant and changed reward fields, as a figure's title names them."""
    changes = ", ".join(f"{k} = {v:g}" for k, v in results.task["reward_changes"])
    return results.task["plant_name"] + (f", {changes}" if changes else "")


@dataclass(frozen=True)
class FigureInputs:
    """Everything a figure may draw from, one object handed to every figure (reproduce.py builds it).

    task        the plant and task of the run (its ``plant`` and ``reward`` configs)
    results     the run's results (results_json.Results: summaries per part, reward studies, claims)
    logs        {agent: [training log of each main-part seed]}
    first_seed  {agent: evaluation of its first training seed's main run, or of a fixed agent}: the
                per-episode figures draw these
    tasks       this run's results and its sibling folders' (reproduce.sibling_tasks), for Fig. 11
    seed_evals  {learned agent: [evaluation of each training seed's main run]}, for Fig. 12
    """

    task: object
    results: results_json.Results
    logs: dict
    first_seed: dict
    tasks: tuple
    seed_evals: dict


@dataclass(frozen=True)
class FigureSpec:
    """One figure: its name (``--only``), the file it is saved as, and how it is drawn from a FigureInputs."""

    name: str
    file: str
    draw: object          # callable(path, FigureInputs)
    needs: str            # what it draws from, in words


FIGURES = {spec.name: spec for spec in (
    FigureSpec("fig1", "agent_hvac_loop", lambda p, d: figure1(p, d.task), "the task"),
    FigureSpec("fig2", "hrl_loop", lambda p, d: figure2(p), "nothing (a diagram)"),
    FigureSpec("fig3", "episode_return", lambda p, d: figure3(p, d.logs), "training logs"),
    FigureSpec("fig4", "rewards", lambda p, d: figure4(p, d.first_seed), "first-seed evaluations"),
    FigureSpec("fig5", "chiller1", lambda p, d: figure_chiller(p, d.first_seed, 0), "first-seed evaluations"),
    FigureSpec("fig6", "chiller2", lambda p, d: figure_chiller(p, d.first_seed, 1), "first-seed evaluations"),
    FigureSpec("fig7", "temperature", lambda p, d: figure7(p, d.first_seed, d.task.reward),
               "first-seed evaluations, the reward's constraint"),
    FigureSpec("fig8", "power", lambda p, d: figure8(p, d.first_seed), "first-seed evaluations"),
    FigureSpec("fig9", "tradeoff", lambda p, d: figure9(p, d.results),
               "the limited part's summary"),
    FigureSpec("fig10", "startup_sensitivity",
               lambda p, d: figure10(p, d.results.reward_studies["sensitivity"], d.task.reward.alpha_h),
               "the start-up sensitivity study"),
    FigureSpec("fig11", "across_tasks", lambda p, d: figure11(p, list(d.tasks)),
               "this run's results and those of the sibling output folders"),
    FigureSpec("fig12", "inside_hrl", lambda p, d: figure12(p, d.logs, d.seed_evals, d.task.reward),
               "HRL's training logs and the evaluations of its seeds"),
    FigureSpec("fig13", "hrl_variants", lambda p, d: figure13(p, d.results), "the summary of HRL's variants"),
    FigureSpec("fig14", "core_seconds", lambda p, d: figure14(p, d.results),
               "the evaluated snapshots and their trainings' core-seconds (budget)"),
    FigureSpec("fig15", "budget", lambda p, d: figure15(p, d.results), "the evaluated snapshots (budget)"),
)}


def draw_figures(which: list, folder: str, inputs: FigureInputs) -> list:
    """Draw the named figures of FIGURES into ``folder``; returns their paths."""
    paths = []
    for name in tqdm(which, desc="figures", unit="fig"):
        path = os.path.join(folder, f"{name}_{FIGURES[name].file}.png")
        FIGURES[name].draw(path, inputs)
        paths.append(path)
    return paths

