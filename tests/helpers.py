"""Small shared helpers for the tests: run one episode of a controller and summarise it."""
import signal

import numpy as np

import sim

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
