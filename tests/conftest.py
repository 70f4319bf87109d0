"""Make the flat top-level modules (sim, agents, ...) importable from tests/; the fixtures two test modules
share; the pipeline runs queued at the session's start."""
import os
import pathlib
import shutil
import sys

# One BLAS thread, as every command of the project runs its NumPy (reproduce.py's workers, hvac_hrl.py,
# bench.py, the tutorial's first line). With OpenBLAS's default of a thread a core, its threads spin against
# any other load on the machine: a learning test took 50 s instead of 5 beside a training run.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before anything below imports NumPy

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import pytest  # noqa: E402  (after the path: the fixtures below import the project's modules)

import baselines  # noqa: E402
import sim  # noqa: E402
from helpers import BOUND_SEEDS, PipelineQueue  # noqa: E402


@pytest.fixture(scope="session")
def preset_plans():
    """{preset: {seed: (energy-optimal episode energy (kWh), its actions (T, 2n))}}, a hand-over, on
    BOUND_SEEDS."""
    out = {}
    for preset in ("paper", "realistic"):
        plant, out[preset] = sim.plant_preset(preset), {}
        for seed in BOUND_SEEDS:
            actions, _, energy, _, feasible = baselines.EnergyOptimalController(plant).plan(seed)
            assert feasible
            out[preset][seed] = (energy, actions)
    return out


@pytest.fixture(scope="session")
def preset_optimal(preset_plans):
    """{preset: {seed: energy-optimal episode energy (kWh), a hand-over}} on BOUND_SEEDS, both presets."""
    return {preset: {seed: plan[0] for seed, plan in plans.items()} for preset, plans in preset_plans.items()}


SIBLING_AGENTS = "dmpo,marl,hrl"     # HRL and the two agents it is compared with across tasks
# --quick runs at the edges of the task's ranges (tests/test_reproduce_faults.py): one chiller, all of it
# desired (Fig. 6 has no chiller 2 to draw), and none desired (the energy bound and the optimal energy: 0 kWh)
EDGE_RUNS = {"one_chiller": ["--chillers", "1", "--n-desired", "1"], "none_desired": ["--n-desired", "0"]}


@pytest.fixture(scope="session", autouse=True)
def pipelines(request, tmp_path_factory):
    """The --quick runs test_reproduce reads, queued at the session's first test if a collected test will
    need them. "quick": ``python reproduce.py --quick``, the paper task, every agent and figure (its
    quick_run). For sibling_runs, three tasks in sibling folders: a copy of "quick" as the paper task;
    "realistic", the realistic plant at alpha_h = 10 (HRL, MARL, DMPO); and last, so that its Fig. 11 and
    TASKS.md gather the other two, "alpha_h10", the paper plant at alpha_h = 10, HRL alone, run in a folder
    that holds the paper task's checkpoints, evaluations and studies (none of which it may reuse). For
    edge_runs, EDGE_RUNS, HRL alone on one training seed and two evaluation seeds."""
    needed = {name for item in request.session.items for name in item.fixturenames}
    queue, logs = PipelineQueue(), tmp_path_factory.mktemp("logs")
    siblings = tmp_path_factory.mktemp("siblings")
    ten = siblings / "results_alpha_h10"

    def copy_for_the_siblings(run):
        shutil.copytree(run["out"], siblings / "results")
        for saved in ("checkpoints", "eval"):
            shutil.copytree(run["out"] / saved, ten / saved)
        run["copied_checkpoints"] = {p.name for p in (ten / "checkpoints").glob("*.npz")}

    if needed & {"quick_run", "sibling_runs", "feedback_controller_run"}:
        queue.add("quick", ["--quick", "--out", tmp_path_factory.mktemp("quick") / "results", "--jobs", "1"],
                  logs / "quick.txt", copy_for_the_siblings if "sibling_runs" in needed else None)
    if "sibling_runs" in needed:
        realistic = siblings / "results_realistic_alpha_h10"
        queue.add("realistic", ["--quick", "--plant", "realistic", "--reward", "alpha_h=10", "--agents",
                                SIBLING_AGENTS, "--out", realistic, "--jobs", "1"], logs / "realistic.txt")
        queue.add("alpha_h10", ["--quick", "--reward", "alpha_h=10", "--agents", "hrl", "--out", ten,
                                "--jobs", "1"], logs / "alpha_h10.txt")
    if "edge_runs" in needed:     # the ends of --chillers 1..6 and --n-desired 0..--chillers, one agent each
        for name, flags in EDGE_RUNS.items():
            queue.add(name, ["--quick", *flags, "--agents", "hrl", "--train-seeds", "1", "--eval-seeds", "2",
                             "--out", tmp_path_factory.mktemp(name) / "results", "--jobs", "1"],
                      logs / f"{name}.txt")
    queue.start()
    yield queue
    queue.stop()


@pytest.fixture(scope="session")
def feedback_controller_run(pipelines, tmp_path_factory):
    """``--quick --controller tiny_controllers:feedback`` in a copy of the quick run (its figures left out,
    Figs. 9 and 11 drawn, the two that draw a controller), run once for the two tests that read it
    (test_reproduce's row beside ours, test_reproduce_faults' redraw from its saved evaluation): each copies
    the folder before changing it. Its registry, controllers and sys.path are undone afterwards."""
    import figures
    import registry
    import reproduce
    out = tmp_path_factory.mktemp("feedback_controller") / "run"
    shutil.copytree(pipelines.finished("quick")["out"], out, ignore=shutil.ignore_patterns("fig*.png"))
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(pathlib.Path(__file__).resolve().parent))
        patch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
        patch.setattr(reproduce, "EXTERNAL", {})
        patch.setattr(reproduce, "FAILED", {})
        patch.setattr(figures, "FIGURES", {name: figures.FIGURES[name] for name in ("fig9", "fig11")})
        status = reproduce.main(["--quick", "--controller", "tiny_controllers:feedback", "--out", str(out)])
    assert status == 0
    return out
