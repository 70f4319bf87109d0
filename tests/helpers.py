"""Small shared helpers for the tests: run one episode of a controller and summarise it; run the pipeline
in a process of its own."""
import os
import pathlib
import signal
import subprocess
import sys
import threading

import numpy as np

import sim

ROOT = pathlib.Path(__file__).resolve().parents[1]

# Twenty scenario seeds; the last two fix the dry-bulb amplitude at the ends of its range (paper §5.2:
# 1..10 °F).
SEEDS = list(range(20))
OPTIONS = [None] * 18 + [{"dry_bulb_amplitude_f": 1.0}, {"dry_bulb_amplitude_f": 10.0}]
# The evaluation's first five scenario seeds (reproduce.py's EVAL_SEEDS start at 10000): the energy bound's
# and the return bound's tests run on these.
BOUND_SEEDS = [10000, 10001, 10002, 10003, 10004]


def run_episode(controller, seed=0, options=None, env=None):
    """One episode; returns per-step arrays and totals."""
    env = env or sim.ChillerPlantEnv()
    obs, info = env.reset(seed=seed, options=options)
    controller.reset(seed)
    prev_enabled = info["enabled"].copy()
    temps, powers, rewards, starts, held = [], [], [], 0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(controller.act(obs, info))
        temps.append(info["temperature_f"])
        powers.append(info["power_kw"])
        rewards.append(reward)
        starts += int((info["enabled"] & ~prev_enabled).sum())   # starts that happened (enabled = what ran)
        held += int(info["held_off"].sum())                       # start requests a lockout held
        prev_enabled = info["enabled"].copy()
        assert not terminated
        if truncated:
            break
    temps, reward_config = np.array(temps), env.reward_config
    return {
        "temperature": temps,
        "power": np.array(powers),
        "energy_kwh": float(np.sum(powers) * env.plant.step_s / 3600.0),
        "violations": int(np.sum((temps < reward_config.constraint_low_f)
                                 | (temps > reward_config.constraint_high_f))),
        "in_band": float(np.mean((temps >= reward_config.band_low_f) & (temps <= reward_config.band_high_f))),
        "starts": starts,
        "held_starts": held,
        "return": float(np.sum(rewards)),
    }


def sigint_as_in_a_terminal():
    """``preexec_fn`` for a subprocess a test sends Ctrl-C: SIGINT back to its default disposition, as a
    terminal's foreground job has it. A shell's background job (``cmd &``, nohup) ignores SIGINT and its
    children inherit that, so without this the Ctrl-C tests fail whenever the suite runs in the background."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


WAIT_S = 1200     # for the queue's runs (51 s in all on an idle 2-core machine)


class PipelineQueue:
    """``python reproduce.py <argv>`` runs, as a user runs them (their own process, umask 022 so that the
    files they write have a known mode, their console into a log), one after another in a thread: started
    with the session, they use the machine's second core while pytest runs its tests on the first."""

    def __init__(self):
        self.runs, self._stopped, self._lock = {}, False, threading.Lock()
        self._thread = threading.Thread(target=self._work, daemon=True)

    def add(self, name: str, argv: list, log, then=None):
        """Queues run ``name``; ``then(run)``, if given, is called in the thread once it has succeeded,
        before anyone waiting for it goes on (so it sees the run's files as the run left them)."""
        self.runs[name] = {"argv": [str(a) for a in argv], "out": argv[argv.index("--out") + 1], "log": log,
                           "done": threading.Event(), "status": None, "process": None, "then": then,
                           "error": None}

    def start(self):
        self._thread.start()

    def _work(self):
        error = None
        for run in self.runs.values():
            try:
                if error is None:
                    self._run(run)
            except Exception as failure:       # told to whoever waits, for this run and every later one
                error = failure
            run["error"] = error
            run["done"].set()

    def _run(self, run: dict):
        with self._lock, open(run["log"], "w") as console:
            if self._stopped:
                raise RuntimeError("the session ended before this run started")
            run["process"] = subprocess.Popen([sys.executable, "reproduce.py"] + run["argv"], cwd=ROOT,
                                              stdout=console, stderr=subprocess.STDOUT, umask=0o022,
                                              start_new_session=True)
        run["status"] = run["process"].wait()
        if run["status"] == 0 and run["then"] is not None:
            run["then"](run)

    def finished(self, name: str) -> dict:
        """Waits for run ``name`` (the runs before it first); returns it (its "out" folder, its "log"), after
        checking that it and what came after it succeeded."""
        run = self.runs[name]
        assert run["done"].wait(timeout=WAIT_S), f"{name} and the runs before it did not finish in {WAIT_S} s"
        if run["error"] is not None:
            raise AssertionError(f"the queue failed before {name} could be used") from run["error"]
        console = run["log"].read_text()
        assert run["status"] == 0 and "Traceback" not in console, console
        return run

    def stop(self):
        """Stops what still runs (the session ended first: -x, a -k selection): SIGTERM, which reproduce.py
        passes on to its workers, then SIGKILL to the run's process group if it is still there after 60 s."""
        with self._lock:
            self._stopped = True
        for run in self.runs.values():
            process = run["process"]
            if process is not None and process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    os.killpg(process.pid, signal.SIGKILL)
                    process.wait()
        self._thread.join(timeout=60)
