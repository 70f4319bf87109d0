"""sim needs no Gymnasium: it imports without it, and asking it to register says what to install.

Runs with or without Gymnasium installed: the child process hides it (``sys.modules["gymnasium"] = None``
makes every import of it fail, as if it were not installed)."""
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROBE = """
import sys
sys.modules["gymnasium"] = None          # any `import gymnasium` now raises ImportError
import sim                               # so this line proves sim imports without it
try:
    sim.register_gymnasium()
except ImportError as error:
    print("ImportError:", error)
else:
    print("no error")
"""


def test_sim_imports_without_gymnasium_and_register_says_what_to_install():
    done = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = done.stdout.strip()
    assert out.startswith("ImportError: sim.register_gymnasium needs Gymnasium"), out
    assert "pip install -r requirements-gym.txt" in out and "pip install gymnasium" in out
