"""Small shared helpers for the tests: run one episode of a controller and summarise it; run the pipeline
in a process of its own."""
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
    temps, cfg = np.array(temps), env.reward_cfg
    return {
        "temperature": temps,
        "power": np.array(powers),
        "energy_kwh": float(np.sum(powers) * env.plant.step_s / 3600.0),
        "violations": int(np.sum((temps < cfg.constraint_low_f) | (temps > cfg.constraint_high_f))),
        "in_band": float(np.mean((temps >= cfg.band_low_f) & (temps <= cfg.band_high_f))),
        "starts": starts,
        "held_starts": held,
        "return": float(np.sum(rewards)),
    }


def sigint_as_in_a_terminal():
    """``preexec_fn`` for a subprocess a test sends Ctrl-C: SIGINT back to its default disposition, as a
    terminal's foreground job has it. A shell's background job (``cmd &``, nohup) ignores SIGINT and its
    children inherit that, so without this the Ctrl-C tests fail whenever the suite runs in the background."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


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
                           "done": threading.Event(), "status": None, "process": None, "then": then}

    def start(self):
        self._thread.start()

    def _work(self):
        for run in self.runs.values():
            with self._lock, open(run["log"], "w") as console:
                if self._stopped:
                    break
                run["process"] = subprocess.Popen([sys.executable, "reproduce.py"] + run["argv"], cwd=ROOT,
                                                  stdout=console, stderr=subprocess.STDOUT, umask=0o022)
            run["status"] = run["process"].wait()
            try:
                if run["status"] == 0 and run["then"] is not None:
                    run["then"](run)
            finally:
                run["done"].set()

    def finished(self, name: str) -> dict:
        """Waits for run ``name``; returns it (its "out" folder, its "log"), after checking it succeeded."""
        run = self.runs[name]
        assert run["done"].wait(timeout=600), f"{name} did not finish in 600 s"
        console = run["log"].read_text()
        assert run["status"] == 0 and "Traceback" not in console, console
        return run

    def stop(self):
        """Stops what still runs (the session ended first: -x, a -k selection); reproduce.py stops its
        workers too."""
        with self._lock:
            self._stopped = True
        for run in self.runs.values():
            if run["process"] is not None and run["process"].poll() is None:
                run["process"].terminate()
                run["process"].wait(timeout=60)
        self._thread.join(timeout=60)
