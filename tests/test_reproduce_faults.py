"""reproduce.py, baselines.py and bench.py met as a user meets them when something is wrong: a results.json
that names code, a controller that fails late or patches the simulator, the edges of the task's ranges,
output that cannot be written, sibling folders of another structure, a stopped or killed run, flags that
would be ignored (issue 38)."""
import errno
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

import baselines
import bench
import figures
import files
import registry
import reports
import reproduce
from helpers import ROOT

EVIL = "import pathlib\npathlib.Path('imported.txt').write_text('ran')\ndef make():\n    return None\n"


@pytest.fixture(scope="module")
def quick_run(pipelines):
    """The folder of ``python reproduce.py --quick`` (conftest's pipelines)."""
    return pipelines.finished("quick")["out"]


@pytest.fixture
def copied_run(quick_run, tmp_path):
    """A copy of the quick run (its figures left out) that a test may change."""
    out = tmp_path / "run"
    shutil.copytree(quick_run, out, ignore=shutil.ignore_patterns("fig*.png"))
    return out


@pytest.fixture
def own_registry(monkeypatch):
    """A --controller registers itself: each test gets the registry and the run's controllers afresh."""
    monkeypatch.syspath_prepend(os.path.join(ROOT, "tests"))
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    monkeypatch.setattr(reproduce, "EXTERNAL", {})
    monkeypatch.setattr(reproduce, "FAILED", {})


def _drawing_only(monkeypatch, *names):
    monkeypatch.setattr(figures, "FIGURES", {name: figures.FIGURES[name] for name in names})


def _rewrite(path, change):
    """results.json's content changed by ``change(content)`` and written again with its checksum, as this
    program writes it (so that only the change, not the checksum, is what a reader meets)."""
    content = files.read_keyed_json(str(path), reproduce.RESULTS_KEY, none_fields=reproduce.NULL_MEANS_NONE)
    change(content)
    files.write_keyed_json(str(path), reproduce.RESULTS_KEY, content)


def _run(argv, cwd=ROOT, shell_tail="", env=None, timeout=300):
    command = " ".join([sys.executable] + [f"'{a}'" for a in argv]) + shell_tail
    return subprocess.run(["bash", "-c", command], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, **(env or {})))


# ---------------------------------------------------------------------------
# 1. --only imports nothing results.json names
# ---------------------------------------------------------------------------
def test_only_never_imports_the_controller_results_json_names(copied_run, tmp_path):
    (tmp_path / "evil.py").write_text(EVIL)
    name = "controller_evil_make"
    _rewrite(copied_run / "results.json", lambda r: (r["controllers"].update({name: "evil:make"}),
                                                      r["controller_sources"].update({name: ""})))
    done = _run([os.path.join(ROOT, "reproduce.py"), "--only", "fig9", "--out", str(copied_run)],
                cwd=tmp_path)
    assert not (tmp_path / "imported.txt").exists(), "results.json made --only import its module"
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert "the saved evaluation" in done.stderr and "controller_evil_make_" in done.stderr
    assert "(python reproduce.py --quick" in done.stderr          # the command to rerun


def test_a_controllers_run_is_redrawn_from_its_saved_evaluation(feedback_controller_run, tmp_path,
                                                                 own_registry, monkeypatch, capsys):
    """--only refused every run made with --controller: "the saved evaluation ... is missing" while it was
    there (a --controller's evaluation was never read back, only rerun). The run: conftest's
    feedback_controller_run (status 0 asserted there), copied."""
    _drawing_only(monkeypatch, "fig9")
    run = tmp_path / "run"
    shutil.copytree(feedback_controller_run, run)
    monkeypatch.setattr(reproduce, "in_own_process", lambda *a: pytest.fail("--only ran the controller"))
    (run / "fig9_tradeoff.png").unlink()
    capsys.readouterr()
    reproduce.main(["--only", "fig9", "--out", str(run)])
    assert "redrew" in capsys.readouterr().out and (run / "fig9_tradeoff.png").exists()


# ---------------------------------------------------------------------------
# 2. A controller that fails late, or patches the simulator
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("factory, raised", [("late_exit", "SystemExit"),     # late NaN: test_reproduce
                                             ("late_interrupt", "KeyboardInterrupt")])
def test_a_controller_that_fails_late_is_named_and_the_rest_is_written(copied_run, own_registry, monkeypatch,
                                                                       capsys, factory, raised):
    """sys.exit() in act() ended the run with status 0 and no row; a raise ended it in a traceback naming
    neither the controller, the seed nor the step."""
    _drawing_only(monkeypatch, "fig1")
    (copied_run / "results.json").unlink()
    status = reproduce.main(["--quick", "--controller", f"tiny_controllers:{factory}", "--out",
                             str(copied_run)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1
    assert err[-1].startswith(f"error: --controller tiny_controllers:{factory} failed on scenario seed 10000 "
                              f"at step 6 of 144 ({raised}"), err[-1]
    assert err[-1].endswith("are written without its row")
    results = reproduce.read_results(str(copied_run / "results.json"))
    assert results.controllers == {} and results.has("hbp")
    assert (copied_run / "RESULTS.md").exists() and (copied_run / "TASKS.md").exists()


def test_baselines_py_names_a_controller_that_exits_late():
    """`baselines.py --controller` whose act() calls sys.exit(0) ended with status 0, its row missing."""
    done = _run([os.path.join(ROOT, "baselines.py"), "--seeds", "1", "--controller",
                 "tiny_controllers:late_exit"], cwd=os.path.join(ROOT, "tests"))
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert "--controller tiny_controllers:late_exit failed during its evaluation" in done.stderr, done.stderr


def test_a_controller_that_patches_the_simulator_changes_no_other_row(quick_run, copied_run, own_registry,
                                                                      monkeypatch):
    """A --controller ran in the evaluating process: one that monkeypatched sim's step changed HBP's row."""
    _drawing_only(monkeypatch, "fig1")
    for saved in (copied_run / "eval").glob("hbp_*.npz"):      # HBP evaluated again, beside the controller
        saved.unlink()
    assert reproduce.main(["--quick", "--controller", "tiny_controllers:patches_sim", "--out",
                           str(copied_run)]) == 0
    ours, before = (reproduce.read_results(str(f / "results.json")) for f in (copied_run, quick_run))
    assert ours.row("hbp") == before.row("hbp") and ours.row("optimal") == before.row("optimal")
    assert ours.mean("controller_tiny_controllers_patches_sim", "task_return") > 1e6   # it patched its own


# ---------------------------------------------------------------------------
# 3. The edges of the task's ranges
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def edge_runs(pipelines):
    """conftest's EDGE_RUNS, each finished (no traceback, status 0)."""
    return {name: pipelines.finished(name)["out"] for name in ("one_chiller", "none_desired")}


def test_quick_runs_at_the_edges_of_the_ranges_run_end_to_end(edge_runs):
    """--chillers 1 --n-desired 1 died drawing Fig. 6 (no chiller 2); --n-desired 0 refused its own energy
    bounds of 0 kWh as a stale file."""
    for name, out in edge_runs.items():
        for written in ("results.json", "timings.json", "RESULTS.md", "TASKS.md", "fig6_chiller2.png",
                        "fig13_hrl_variants.png"):
            assert (out / written).exists(), (name, written)
    one = reproduce.read_results(str(edge_runs["one_chiller"] / "results.json"))
    assert one.task["chillers"] == 1
    # no upper bound for one chiller: read back as none (not NaN), so TASKS.md says so
    assert one.limits.return_upper_bound is None and one.limits.best_over_bound is None
    assert "(no bound)" in reports.tasks_markdown([{"name": "one", "results": one}])
    limits = reproduce.read_results(str(edge_runs["none_desired"] / "results.json")).limits
    assert limits.lower_bound_kwh == 0.0


# ---------------------------------------------------------------------------
# 4. Output that cannot be written
# ---------------------------------------------------------------------------
def test_help_on_an_ascii_terminal_escapes_what_it_cannot_show():
    for command in ("reproduce.py", "hvac_hrl.py"):
        done = _run([command, "--help"], env={"PYTHONIOENCODING": "ascii"})
        assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
        assert "\\xa7" in done.stdout, command       # '§', escaped


def test_a_full_stdout_loses_no_result_and_ends_in_one_line(copied_run):
    """`reproduce.py --quick > /dev/full` ended in a traceback before results.json was written;
    --print-jobs, baselines.py and bench.py in a traceback too; `baselines.py >&-` on flush."""
    (copied_run / "results.json").unlink()
    done = _run(["reproduce.py", "--quick", "--agents", "hrl", "--out", str(copied_run)],
                shell_tail=" > /dev/full")
    full = "error: cannot write to stdout (No space left on device)"
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip().splitlines()[-1] == f"{full}; every file of the run was written in " + str(
        copied_run)
    assert reproduce.read_results(str(copied_run / "results.json")).agents == ["hrl"]
    for argv in (["reproduce.py", "--quick", "--print-jobs"], ["baselines.py", "--seeds", "1"],
                 ["bench.py", "--only", "env_single", "--repeats", "1"]):
        done = _run(argv, shell_tail=" > /dev/full")
        assert done.returncode == 1 and "Traceback" not in done.stderr, (argv, done.stderr)
        assert done.stderr.strip().splitlines()[-1].startswith(full), argv
    done = _run(["baselines.py", "--seeds", "1"], shell_tail=" >&-")
    assert done.returncode == 0 and done.stderr == "", done.stderr


def test_a_file_that_cannot_be_written_ends_in_one_line_naming_it(copied_run, monkeypatch):
    """A full disk or a read-only --out ended in an OSError traceback."""
    _drawing_only(monkeypatch, "fig1")
    write = files.atomic_write

    def full(path, content):
        if path.endswith("RESULTS.md"):
            raise OSError(errno.ENOSPC, "No space left on device", path)
        write(path, content)
    monkeypatch.setattr(files, "atomic_write", full)
    (copied_run / "results.json").unlink()
    with pytest.raises(SystemExit) as stop:
        reproduce.main(["--quick", "--out", str(copied_run)])
    assert str(stop.value).startswith(f"error: cannot write {copied_run / 'RESULTS.md'} (No space left on "
                                      "device); every file written before it is kept"), stop.value
    assert (copied_run / "results.json").exists()           # written before


def test_hvac_hrl_on_a_full_disk_ends_in_one_line(tmp_path, monkeypatch):
    """python hvac_hrl.py with a full or read-only --out ended in an OSError traceback."""
    import hvac_hrl

    def full(controller, log, folder, key):
        raise OSError(errno.ENOSPC, "No space left on device", os.path.join(folder, key + ".npz"))
    monkeypatch.setattr(hvac_hrl, "save_training", full)
    monkeypatch.setattr(sys, "argv", ["hvac_hrl.py", "--agent", "dmpo", "--profile", "quick", "--steps",
                                      "144", "--out", str(tmp_path / "out"), "--eval-seeds", "0"])
    with pytest.raises(SystemExit) as stop:
        hvac_hrl.run_command_line()
    assert str(stop.value).startswith(f"error: cannot write {tmp_path / 'out'}/dmpo_main_seed0_"), stop.value
    assert "(No space left on device); every file written before it is kept" in str(stop.value)


# ---------------------------------------------------------------------------
# 5. Siblings and --only of another structure; results.json's checksum
# ---------------------------------------------------------------------------
SIBLINGS = {
    "swap_string": lambda r: r["limits"].update(swap_value="high"),
    "code_null": lambda r: r.update(code=None),
    "code_text": lambda r: r.update(code="abc"),
    "no_task": lambda r: r.pop("task"),
}


def test_a_sibling_of_another_structure_is_skipped_with_one_line(quick_run, tmp_path):
    """A string swap_value, code null or a string, deep nesting or garbage broke this run's Fig. 11; a number
    edited by hand went into TASKS.md as written."""
    ours = tmp_path / "results"
    ours.mkdir()
    shutil.copy(quick_run / "results.json", ours / "results.json")
    results = reproduce.read_results(str(ours / "results.json"))
    folders = {}
    for name, change in SIBLINGS.items():
        folders[name] = tmp_path / f"results_{name}"
        folders[name].mkdir()
        shutil.copy(quick_run / "results.json", folders[name] / "results.json")
        _rewrite(folders[name] / "results.json", change)
    raw = {"deep": "[" * 100_000 + "]" * 100_000, "garbage": "\x00\xff not json",
           "big_number": '{"key": ' + "9" * 5000 + "}",
           "edited": (quick_run / "results.json").read_text().replace('"swap_value": ', '"swap_value": 9', 1)}
    for name, text in raw.items():
        folders[name] = tmp_path / f"results_{name}"
        folders[name].mkdir()
        (folders[name] / "results.json").write_text(text)
    tasks, lines = reproduce.sibling_tasks(str(ours), results)
    assert [t["folder"] for t in tasks] == [str(ours)]
    for name, folder in folders.items():
        said = [line for line in lines if f"skipping {folder}:" in line]
        assert len(said) == 1 and "cannot be used" in said[0], (name, lines)
    assert "does not match its checksum" in next(line for line in lines if "results_edited:" in line)
    figures.figure11(str(tmp_path / "fig11.png"), list(tasks))


@pytest.mark.parametrize("change, words", [(lambda r: r.pop("eval_seeds"), "eval_seeds"),
                                           (lambda r: r.pop("limits"), "limits"),
                                           (lambda r: r.pop("claims"), "claims"),
                                           (lambda r: r.update(limits="garbage"), "limits must be an object"),
                                           ])
def test_only_on_a_results_json_of_another_structure_refuses_in_one_line(copied_run, change, words):
    _rewrite(copied_run / "results.json", change)
    with pytest.raises(SystemExit) as stop:
        reproduce.main(["--only", "fig1", "--out", str(copied_run)])
    message = str(stop.value)
    assert message.startswith("--only: ") and "cannot be redrawn from" in message, message
    assert words in message, message


def test_only_on_a_results_json_edited_by_hand_refuses(copied_run):
    path = copied_run / "results.json"
    path.write_text(path.read_text().replace('"swap_value": ', '"swap_value": 9', 1))
    with pytest.raises(SystemExit, match="does not match its checksum"):
        reproduce.main(["--only", "fig1", "--out", str(copied_run)])


# ---------------------------------------------------------------------------
# 6. Stops: a killed run or a closed terminal leaves no process
# ---------------------------------------------------------------------------
def _left_in_group(group: int, wait_s: float = 15.0) -> list:
    """The processes of group ``group`` still running (not zombies) after up to ``wait_s`` seconds."""
    deadline = time.time() + wait_s
    while True:
        listed = subprocess.run(["ps", "-A", "-o", "pgid=,stat=,args="], capture_output=True, text=True)
        rows = [row.split(None, 2) for row in listed.stdout.splitlines() if row.strip()]
        left = [row for row in rows if int(row[0]) == group and not row[1].startswith("Z")]
        if not left or time.time() > deadline:
            return left
        time.sleep(0.2)


def _spawned(parent: int) -> list:
    """The processes ``parent`` has spawned (multiprocessing's spawn_main: the pool's manager and workers)."""
    listed = subprocess.run(["ps", "-ww", "--ppid", str(parent), "-o", "args="], capture_output=True,
                            text=True)   # -ww: the whole command line (ps cuts it at 80 columns off a tty)
    return [row for row in listed.stdout.splitlines() if "spawn_main" in row]


def _start_training(tmp_path) -> subprocess.Popen:
    """A real run into tmp_path/run, returned once it prints "training:"; its stderr goes to
    tmp_path/stderr.txt (a pipe nobody reads fills up and blocks the run: warnings and the progress bar)."""
    # 10 rounds of --quick's 8 buildings: a training of seconds even on an idle machine, so that the pool's
    # manager and worker are seen alive (one round was over before a loaded machine's ps saw them)
    stderr = open(tmp_path / "stderr.txt", "w")
    process = subprocess.Popen([sys.executable, "reproduce.py", "--quick", "--agents", "ddpg", "--steps",
                                "11520", "--train-seeds", "1", "--out", str(tmp_path / "run"), "--jobs", "1"],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=stderr, text=True,
                               start_new_session=True,
                               env=dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1"))
    stderr.close()
    for line in process.stdout:
        if line.startswith("training:"):
            return process
    raise AssertionError((tmp_path / "stderr.txt").read_text())


def test_a_sigkill_of_the_main_process_while_the_pool_spawns_leaves_no_process(tmp_path):
    """The pool's manager and resource tracker were left running, orphaned, past 60-90 s."""
    process = _start_training(tmp_path)
    deadline = time.time() + 60
    while len(_spawned(process.pid)) < 2 and time.time() < deadline:
        time.sleep(0.05)                   # the manager is up; the worker is being spawned
    assert len(_spawned(process.pid)) == 2, "the run spawned no manager and worker in 60 s"
    process.kill()
    process.wait()
    assert not _left_in_group(process.pid), "a process of the killed run is still alive"


def test_a_sighup_stops_a_run_as_sigterm_does(tmp_path):
    """SIGHUP (the terminal closed) killed the main process alone and left its pool orphaned."""
    process = _start_training(tmp_path)
    deadline = time.time() + 60
    while not list((tmp_path / "run" / "checkpoints").glob("*.npz")) and time.time() < deadline:
        time.sleep(0.1)                    # training: the pool is up
    process.send_signal(signal.SIGHUP)
    process.communicate(timeout=60)
    err = (tmp_path / "stderr.txt").read_text()
    assert process.returncode == 129, err
    assert err.strip().splitlines()[-1] == "interrupted; rerun the same command to resume", err
    assert "Traceback" not in err, err
    assert not _left_in_group(process.pid), "a process of the stopped run is still alive"


# ---------------------------------------------------------------------------
# 7. Flags that would be accepted and ignored
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("main, argv, words", [
    (reproduce.main, ["--only", "fig1", "--jobs", "1"], "--only redraws from the saved results in --out and "
                                                       "takes no --jobs"),
    (reproduce.main, ["--only", "fig1", "--plant", "paper"], "takes no --plant"),     # even at its default
    (reproduce.main, ["--quick", "--out", " "], "--out takes a folder's name, got ' '"),
    (bench.main, ["--only", ""], "--only takes part of a figure's name"),
    (baselines.main, ["--controller", ""], "--controller takes MODULE:FACTORY"),
])
def test_a_flag_that_would_be_ignored_is_refused(main, argv, words, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2 and words in capsys.readouterr().err


def test_results_md_names_the_cpu_python_and_numpy(quick_run):
    """Issue 37: a run's times mean little without the machine they were measured on."""
    text = (quick_run / "RESULTS.md").read_text()
    import platform

    import numpy as np
    assert (f"on {reproduce.cpu_model()} (" in text and f"Python {platform.python_version()}" in text
            and f"NumPy {np.__version__}" in text)
