"""Our SAC beside Stable-Baselines3's, on the same task and scenarios: the cross-check of issue 34.

Both learners at SB3's default settings (registry's ``sac_sb3``: 256 x 256, Adam 3e-4, batch 256, gamma 0.99,
one update per env step, one building, 100,000 env steps) on realistic alpha_h = 10, each training seed's
greedy controller evaluated on the project's 20 evaluation scenarios (seeds 10,000-10,019) by
``baselines.evaluate``, the one definition of every metric. Means with 95% bootstrap intervals over
training seeds and scenarios (``claims.summarise``), and P(ours > SB3's) in task return
(``claims.return_improvements``).

Run it in the venv of docs/USING_WITH_SB3.md (it loads SB3's models), from the repository's root:

    python docs/sac_crosscheck.py --ours CHECKPOINTS_FOLDER --sb3 MODEL.zip [MODEL.zip ...] --out FILE.json

``--ours`` is the ``--out`` of ``python hvac_hrl.py --agent sac_sb3 ...`` (its ``sac_sb3_main_seed*`` files
are taken); each ``--sb3`` model is one of ``python docs/sb3_controller.py train ... --out MODEL.zip`` (its
.json beside it holds its training time). Prints a markdown table; writes the numbers to ``--out``.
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


def _episodes(controller) -> dict:
    result = baselines.evaluate(controller, EVAL_SEEDS, **TASK)
    return {m: np.asarray(result["episodes"][m], dtype=float) for m in METRICS}


def ours(folder: str) -> tuple:
    """(per-seed episode metrics, ms per env step of each training, file names) of every sac_sb3 training
    in ``folder``."""
    paths = sorted(p for p in glob.glob(os.path.join(folder, "sac_sb3_main_seed*.npz")))
    if not paths:
        sys.exit(f"no sac_sb3_main_seed*.npz in {folder}: train with python hvac_hrl.py --agent sac_sb3 ...")
    rows, ms = [], []
    for path in paths:
        rows.append(_episodes(hvac_hrl.load_controller(path)))
        with open(path[:-len(".npz")] + "_log.json", encoding="utf-8") as f:
            log = json.load(f)
        ms.append(1000.0 * log["wall_time_s"] / log["total_env_steps"])
    return rows, ms, [os.path.basename(p) for p in paths]


def sb3(models: list) -> tuple:
    """The same for SB3 models saved by docs/sb3_controller.py (its .json: steps and training seconds)."""
    from sb3_controller import make_controller
    rows, ms = [], []
    for path in models:
        rows.append(_episodes(make_controller(path)))
        meta = json.loads(pathlib.Path(path).with_suffix(".json").read_text())
        ms.append(1000.0 * meta["train_seconds"] / meta["steps"])
    return rows, ms, [os.path.basename(p) for p in models]


def _stack(rows: list) -> dict:
    return {m: np.stack([r[m] for r in rows]) for m in METRICS}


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
    parser.add_argument("--ours", required=True,
                        help="the folder of python hvac_hrl.py --agent sac_sb3 trainings")
    parser.add_argument("--sb3", required=True, nargs="+", help="SB3 models (.zip) of docs/sb3_controller.py")
    parser.add_argument("--out", required=True, help="where to write the numbers (JSON)")
    args = parser.parse_args(argv)
    rows_ours, ms_ours, names_ours = ours(args.ours)
    rows_sb3, ms_sb3, names_sb3 = sb3(args.sb3)
    lines, numbers = table({"ours": _stack(rows_ours), "sb3": _stack(rows_sb3)},
                           {"ours": ms_ours, "sb3": ms_sb3})
    numbers["files"] = {"ours": names_ours, "sb3": names_sb3}
    print("\n".join(lines))
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(numbers, f, indent=1, default=float)
        f.write("\n")


if __name__ == "__main__":
    main()
