"""What another CPU can change: the checks behind docs/CROSS_CPU.md (issue 37, item 7).

Each check runs in a fresh child process under one "knob" (an environment a process can be started in) and
prints a SHA-256 of its results; the parent compares them with the reference knob, bit for bit:

    ops       the operations the learners use (matrix products, reductions, exp, log, tanh, ...) in float32,
              the learners' dtype, and the simulator's exp, log, power, sin, cos in float64, on the default
              profile's shapes (batch 256, 16 sampled actions, 64 units,
              51 atoms, the HLA's 24 joint actions), each also on data placed 8, 16, 24, 32 bytes off a
              64-byte boundary (the alignment a heap gives differs between processes and interpreters);
    training  one short training of the default profile's networks and update schedule (2 buildings, 2
              episodes, min_replay 256: 576 learner updates in its second episode), its learners' weights,
              under the reference, 2 threads, PYTHONHASHSEED=1 and each ``--python``.

The knobs: the OpenBLAS threads (``openblas_set_num_threads``: OPENBLAS_NUM_THREADS itself is capped at
the cores, so this is how a 2-core machine emulates a larger one's default of one thread a core), the
OpenBLAS kernel (OPENBLAS_CORETYPE, the names of its DYNAMIC_ARCH build), NumPy's SIMD dispatch
(NPY_DISABLE_CPU_FEATURES), glibc's choice of its libm variants (GLIBC_TUNABLES), hash randomisation
(PYTHONHASHSEED) and, with ``--python``, another interpreter that has NumPy installed.
From the repository's root:

    python docs/cross_cpu.py ops                                  # 65 s on 2 loaded cores, 11 s of CPU
    python docs/cross_cpu.py training --agent dmpo                # 17 min on 2 loaded cores, 76 s of CPU
    python docs/cross_cpu.py ops --python /path/to/python3.11.2   # the same, and that interpreter
"""
from __future__ import annotations

import argparse
import ctypes
import dataclasses
import glob
import hashlib
import json
import os
import pathlib
import subprocess
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:            # plumbing: run as a script from docs/, import the flat modules
    sys.path.insert(0, str(ROOT))

# name -> (environment variables, OpenBLAS threads); the first is the reference: what reproduce.py's
# training workers run with (one BLAS thread), this machine's kernel and dispatch
KNOBS = {
    "1 thread (reference)": ({}, 1),
    "2 threads": ({}, 2),
    "4 threads": ({}, 4),
    "8 threads": ({}, 8),
    "CORETYPE=Zen": ({"OPENBLAS_CORETYPE": "Zen"}, 1),
    "CORETYPE=Haswell": ({"OPENBLAS_CORETYPE": "Haswell"}, 1),
    "CORETYPE=Sandybridge": ({"OPENBLAS_CORETYPE": "Sandybridge"}, 1),
    "CORETYPE=Nehalem": ({"OPENBLAS_CORETYPE": "Nehalem"}, 1),
    "no X86_V3 (AVX2, FMA3)": ({"NPY_DISABLE_CPU_FEATURES": "X86_V3"}, 1),
    "glibc's libm without FMA": ({"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"}, 1),
    "PYTHONHASHSEED=1": ({"PYTHONHASHSEED": "1"}, 1),
}
OFFSETS = (0, 8, 16, 24, 32)   # bytes after a 64-byte boundary


def openblas():
    """NumPy's bundled OpenBLAS (scipy-openblas, 64-bit integers: its symbols end in 64_)."""
    libs = os.path.join(os.path.dirname(np.__file__), "..", "numpy.libs")
    return ctypes.CDLL(glob.glob(os.path.join(libs, "libscipy_openblas*"))[0])


def blas_state() -> str:
    lib = openblas()
    lib.scipy_openblas_get_corename64_.restype = ctypes.c_char_p
    name, threads = lib.scipy_openblas_get_corename64_().decode(), lib.scipy_openblas_get_num_threads64_()
    return f"{name}, {threads} threads"


def _at_offset(a, offset: int):
    """A copy of ``a`` whose data starts ``offset`` bytes after a 64-byte boundary."""
    buf = np.empty(a.nbytes + 128, np.uint8)
    start = (-buf.ctypes.data) % 64 + offset
    out = buf[start:start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


def op_cases() -> dict:
    """name -> f(place), place(array) -> the array where the op reads it; float32, the default profile's
    shapes (agents.LearnerConfig: batch 256, 16 samples, 64 units, 51 atoms; the HLA's 2^2 x 6 = 24 joint
    actions; an evaluation's 20 episodes side by side)."""
    rng = np.random.default_rng(0)
    f32 = lambda *shape: rng.standard_normal(shape).astype(np.float32)
    B, N, H, K, J = 256, 16, 64, 51, 24
    x, W, obs, W0, head = f32(N * B, H), f32(H, H), f32(B, 37), f32(37, H), f32(H, J * K)
    logits, weights, v, x20 = f32(B, J, K), np.abs(f32(B, J)), f32(N * B * H), f32(20, H)
    ones, mean_w = np.ones(K, np.float32), np.full(H, 1 / H, np.float32)
    v64 = v.astype(np.float64)   # the simulator computes in float64 (sim.py: entropy, reward powers, weather)
    return {
        "matmul (4096,64)@(64,64): critic on sampled actions": lambda s: s(x) @ s(W),
        "matmul (256,37)@(37,64): first layer": lambda s: s(obs) @ s(W0),
        "matmul (64,4096)@(4096,64): a weight gradient": lambda s: s(x).T @ s(x),
        "matmul (256,64)@(64,1224): HLA critic head, training": lambda s: s(x[:B]) @ s(head),
        "matmul (20,64)@(64,1224): HLA critic head, 20 episodes": lambda s: s(x20) @ s(head),
        "matmul (20,64)@(64,64): a layer, 20 episodes": lambda s: s(x20) @ s(W),
        "gemv (4096,64)@(64,): layer-norm mean": lambda s: s(x) @ s(mean_w),
        "gemv (6144,51)@(51,): softmax total": lambda s: s(logits) @ s(ones),
        "batched (256,1,24)@(256,24,51): mixture": lambda s: s(weights)[:, None, :] @ s(logits),
        "sum axis 0 (4096,64): bias gradient": lambda s: s(x).sum(axis=0),
        "sum, all 262,144": lambda s: s(v).sum(),
        "mean axis -1 (4096,64)": lambda s: s(x).mean(axis=-1),
        "exp": lambda s: np.exp(s(v)),
        "log": lambda s: np.log(np.abs(s(v)) + np.float32(1e-3)),
        "tanh": lambda s: np.tanh(s(v)),
        "sin + cos": lambda s: np.sin(s(v)) + np.cos(s(v)),
        "sqrt": lambda s: np.sqrt(np.abs(s(v))),
        "logaddexp": lambda s: np.logaddexp(s(v), np.float32(0.5) * s(v)),
        "float64 exp": lambda s: np.exp(s(v64)),
        "float64 log": lambda s: np.log(np.abs(s(v64)) + 1e-3),
        "float64 power 1.5": lambda s: np.abs(s(v64)) ** 1.5,
        "float64 sin + cos": lambda s: np.sin(s(v64)) + np.cos(s(v64)),
    }


def run_ops() -> dict:
    """name -> [digest at each of OFFSETS]."""
    out = {}
    for name, f in op_cases().items():
        out[name] = [hashlib.sha256(np.ascontiguousarray(f(lambda a, o=o: _at_offset(a, o))).tobytes())
                     .hexdigest()[:12] for o in OFFSETS]
    return out


def run_training(agent: str, threads: int) -> dict:
    """A short training of ``agent``'s default-profile config on 2 buildings at ``threads`` BLAS threads: its
    weights' digest and the task return of each of its 2 episodes."""
    import agents
    import hvac_hrl

    class at_knob(agents.one_blas_thread):   # hvac_hrl.train runs at one thread; the knob needs its count
        def __enter__(self):
            super().__enter__()
            if self.found is not None:
                self.found[1](threads)
            return self
    agents.one_blas_thread = at_knob
    config, _ = hvac_hrl.training_config(agent, "default")
    config = dataclasses.replace(config, num_envs=2,
                                 learner_overrides={**config.learner_overrides, "min_replay": 256})
    controller, log = hvac_hrl.train(agent, 2 * 2 * 144, seed=0, config=config, progress=False)
    arrays = hvac_hrl.checkpoint_arrays(controller)
    digest = hashlib.sha256()
    for key in sorted(arrays):
        digest.update(key.encode())
        digest.update(np.asarray(arrays[key]).tobytes())
    return {"weights": digest.hexdigest()[:16], "returns": [float(r) for r in log["episode_return"]]}


def child(args) -> None:
    openblas().scipy_openblas_set_num_threads64_(args.threads)   # before any product
    result = run_ops() if args.check == "ops" else run_training(args.agent, args.threads)
    print(json.dumps({"blas": blas_state(), "python": sys.version.split()[0], "result": result}))


def in_children(check: str, runs: dict, agent: str) -> dict:
    """knob -> the child's JSON (or {"error": its last line}); the children run side by side."""
    started = {}
    for knob, (python, env, threads) in runs.items():
        command = [python, __file__, "child", check, "--threads", str(threads), "--agent", agent]
        started[knob] = subprocess.Popen(command, env={**os.environ, **env}, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, text=True)
    results = {}
    for knob, process in started.items():
        out, err = process.communicate()
        if process.returncode != 0:
            results[knob] = {"error": (err.strip().splitlines() or [f"exit {process.returncode}"])[-1]}
        else:
            results[knob] = json.loads(out.strip().splitlines()[-1])
    return results


def report(check: str, results: dict) -> None:
    """Print, for each knob, what differs bit for bit from the reference (and what depends on alignment)."""
    reference = next(iter(results.values()))["result"]
    for knob, got in results.items():
        if "error" in got:
            print(f"{knob}: failed: {got['error']}")
            continue
        head = f"{knob} [{got['blas']}, Python {got['python']}]"
        if check == "training":
            same = got["result"]["weights"] == reference["weights"]
            print(f"{head}: weights {'identical' if same else 'DIFFER'}, returns {got['result']['returns']}")
            continue
        differ = [name for name in reference if got["result"][name][0] != reference[name][0]]
        aligned = [name for name, d in got["result"].items() if len(set(d)) > 1]
        print(f"{head}: {len(differ)} of {len(reference)} ops differ" + "".join(f"\n    {n}" for n in differ)
              + (f"; alignment-dependent: {aligned}" if aligned else ""))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("ops", "training"):
        p = sub.add_parser(name)
        p.add_argument("--agent", default="dmpo", help="training: the agent (default dmpo)")
        p.add_argument("--python", action="append", default=[], help="another interpreter, with NumPy")
    p = sub.add_parser("child")
    p.add_argument("check", choices=("ops", "training"))
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--agent", default="dmpo")
    args = parser.parse_args(argv)
    if args.command == "child":
        child(args)
        return
    env_ref, threads_ref = next(iter(KNOBS.values()))
    runs = {knob: (sys.executable, env, threads) for knob, (env, threads) in KNOBS.items()}
    if args.command == "training":   # a knob that changes an op changes a training: ops shows which do
        kept = ("1 thread (reference)", "2 threads", "PYTHONHASHSEED=1")
        runs = {k: v for k, v in runs.items() if k in kept}
    runs.update({f"Python {path}": (path, env_ref, threads_ref) for path in args.python})
    report(args.command, in_children(args.command, runs, args.agent))


if __name__ == "__main__":
    main()
