"""Our SAC beside Stable-Baselines3's, on the same task and scenarios: the cross-check of issue 34.

Both learners at SB3's default settings (registry's ``sac_sb3``: 256 x 256, Adam 3e-4, batch 256, gamma 0.99,
one update per env step, one building, 100,000 env steps) on realistic alpha_h = 10, each training seed's
greedy controller evaluated on the project's 20 evaluation scenarios (seeds 10,000-10,019) by
``baselines.evaluate``, the one definition of every metric. Means with 95% bootstrap intervals over
training seeds and scenarios (``claims.summarise``), and P(ours > SB3's) in task return
(``claims.return_improvements``).

Run it in the venv of docs/USING_WITH_SB3.md (it loads SB3's models), from the repository's root. Each
trained seed is evaluated once into a small JSON of its 20 episodes (kept in docs/sac_crosscheck/, so that
the table can be remade, and seeds added, on a machine that no longer has the models); then the table:

    python docs/sac_crosscheck.py evaluate --ours CHECKPOINT.npz   # of python hvac_hrl.py --agent sac_sb3
    python docs/sac_crosscheck.py evaluate --sb3 MODEL.zip         # of docs/sb3_controller.py train
    python docs/sac_crosscheck.py table                            # every seed evaluated so far

A checkpoint's training time is its log's (the ``_log.json`` beside it), a model's the .json that
``docs/sb3_controller.py train`` writes beside it. ``table`` prints markdown and writes the numbers to
docs/sac_crosscheck/table.json.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:            # plumbing: run as a script from docs/, import the flat modules
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs"))

import baselines  # noqa: E402
import claims  # noqa: E402
import hvac_hrl  # noqa: E402
import sim  # noqa: E402

EVAL_SEEDS = list(range(hvac_hrl.EVAL_SEED_BASE, hvac_hrl.EVAL_SEED_BASE + 20))
# The best schedule found on this task by `python reproduce.py --plant realistic --reward alpha_h=10`
# (optimum.best_schedule_return on the same 20 seeds; docs/RESULTS_realistic_alpha_h10.md)
BEST_FOUND = 1792.0
METRICS = ("task_return", "energy_kwh", "chiller_starts", "violation_steps", "handovers", "short_cycles")
TASK = dict(plant=sim.plant_preset("realistic"), reward=sim.RewardConfig(alpha_h=10.0))


FOLDER = ROOT / "docs" / "sac_crosscheck"


def _episodes(controller) -> dict:
    result = baselines.evaluate(controller, EVAL_SEEDS, **TASK)
    return {m: [float(v) for v in result["episodes"][m]] for m in METRICS}


def evaluate_ours(path: str) -> dict:
    """One sac_sb3 training's evaluation and its ms per env step (its log's wall time / env steps)."""
    with open(path[:-len(".npz")] + "_log.json", encoding="utf-8") as f:
        log = json.load(f)
    return {"learner": "ours", "seed": log["seed"], "file": os.path.basename(path),
            "ms_per_env_step": 1000.0 * log["wall_time_s"] / log["total_env_steps"],
            "episodes": _episodes(hvac_hrl.load_controller(path))}


def evaluate_sb3(path: str) -> dict:
    """The same for an SB3 model saved by docs/sb3_controller.py (its .json: seed, steps, training
    seconds)."""
    from sb3_controller import make_controller
    meta = json.loads(pathlib.Path(path).with_suffix(".json").read_text())
    return {"learner": "sb3", "seed": meta["seed"], "file": os.path.basename(path),
            "versions": meta["versions"],
            "ms_per_env_step": 1000.0 * meta["train_seconds"] / meta["steps"],
            "episodes": _episodes(make_controller(path))}


def saved() -> tuple:
    """(matrices {learner: {metric: (S, E)}}, ms per env step {learner: [per seed]}) of every saved seed."""
    rows = {"ours": [], "sb3": []}
    for path in sorted(glob.glob(str(FOLDER / "*_seed*.json"))):
        with open(path, encoding="utf-8") as f:
            row = json.load(f)
        rows[row["learner"]].append(row)
    if not rows["ours"] or not rows["sb3"]:
        sys.exit(f"{FOLDER} needs at least one evaluated seed of each: run evaluate --ours and --sb3 first")
    matrices = {k: {m: np.array([r["episodes"][m] for r in v]) for m in METRICS} for k, v in rows.items()}
    return matrices, {k: [r["ms_per_env_step"] for r in v] for k, v in rows.items()}


def table(matrices: dict, ms: dict) -> tuple:
    """(markdown lines, the numbers) of the side-by-side table."""
    summary = claims.summarise(matrices)
    p = claims.return_improvements(matrices, pairs=(("ours", "sb3"),))[0]
    lines = ["| learner | seeds | task return [95% interval] | / best found | per training seed | energy kWh "
             "| starts | violation steps | hand-overs | short cycles | ms per env step |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    names = {"ours": "ours (`sac_sb3`, NumPy)", "sb3": "Stable-Baselines3 2.9.2 SAC (PyTorch)"}
    for key in ("ours", "sb3"):
        s = summary[key]
        ret = s["task_return"]
        seeds = " ".join(f"{row['task_return']:,.0f}" for row in s["per_seed"])
        lines.append(f"| {names[key]} | {len(s['per_seed'])} | {ret['mean']:,.0f} [{ret['ci_low']:,.0f}, "
                     f"{ret['ci_high']:,.0f}] | {ret['mean'] / BEST_FOUND:.3f} | {seeds} | "
                     f"{s['energy_kwh']['mean']:,.0f} | {s['chiller_starts']['mean']:.1f} | "
                     f"{s['violation_steps']['mean']:.1f} | {s['handovers']['mean']:.1f} | "
                     f"{s['short_cycles']['mean']:.1f} | {np.mean(ms[key]):.1f} |")
    lines.append(f"\nP(ours > SB3's in task return) = {p['p_x_higher']:.2f} "
                 f"[{p['ci_low']:.2f}, {p['ci_high']:.2f}]")
    return lines, {"summary": summary, "p_ours_higher": p, "ms_per_env_step": ms, "best_found": BEST_FOUND,
                   "eval_seeds": EVAL_SEEDS}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    one = commands.add_parser("evaluate", help="evaluate one trained seed into docs/sac_crosscheck/")
    which = one.add_mutually_exclusive_group(required=True)
    which.add_argument("--ours", help="a sac_sb3 checkpoint (.npz) of python hvac_hrl.py --agent sac_sb3")
    which.add_argument("--sb3", help="an SB3 model (.zip) of docs/sb3_controller.py train")
    commands.add_parser("table", help="the side-by-side table of every seed evaluated so far")
    args = parser.parse_args(argv)
    FOLDER.mkdir(exist_ok=True)
    if args.command == "evaluate":
        row = evaluate_ours(args.ours) if args.ours else evaluate_sb3(args.sb3)
        path = FOLDER / f"{row['learner']}_seed{row['seed']}.json"
        path.write_text(json.dumps(row, indent=1) + "\n")
        mean = np.mean(row["episodes"]["task_return"])
        print(f"{path}: task return {mean:,.1f} over {len(EVAL_SEEDS)} scenarios")
        return
    matrices, ms = saved()
    lines, numbers = table(matrices, ms)
    print("\n".join(lines))
    (FOLDER / "table.json").write_text(json.dumps(numbers, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
