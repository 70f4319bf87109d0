"""docs/TUTORIAL.md runs: every ```python block, in order, in one session, pasted into a real ``python3``
prompt from the repository root, the way it reads a paste (line by line, where a blank line ends an
indented block and a top-level line needs one after a compound statement). Where that fails, the prompt's
own reader (``code.InteractiveConsole``) in this process names the block and the line.

The blocks carry their own ``assert``s (the sum of R(t)'s terms is the reward, the bandit learner finds
the best action, ...), so a block that runs but no longer shows what its text claims fails here too.
Each "Read next" line names code as ``module.attribute``; those names must exist, so a rename in the
code that the tutorial does not follow fails this test rather than leaving the reader at a dead end.
What the tutorial states about other files has one source it is checked against: the figures the run
writes (``figures.FIGURES``), the run's time (README's), the CPU time of the paste (measured here).
"""
import code
import importlib
import os
import pathlib
import re
import resource
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "TUTORIAL.md"
MODULES = ("sim", "agents", "baselines", "optimum", "hvac_hrl", "reproduce", "claims", "figures", "reports",
           "files", "checks", "registry")
BLOCK = re.compile(r"^```python\n(.*?)^```\s*$", re.DOTALL | re.MULTILINE)
DOTTED = re.compile(r"`(" + "|".join(MODULES) + r")\.([A-Za-z_][\w.]*)`")
STATED_CPU = re.compile(r"about (\d+) s of CPU time")      # the tutorial's figure for the whole paste
CPU_MARGIN = 2.0      # the paste may take this many times the stated CPU time, so a loaded machine does not
                      # fail it, while a tutorial that states less than half of what it takes does


def python_blocks(text: str) -> list:
    """(first line number, source) of every ```python block, in order."""
    return [(text.count("\n", 0, m.start(1)) + 1, m.group(1)) for m in BLOCK.finditer(text)]


def read_next_names(text: str) -> list:
    """(module, attribute path) of every `module.name` in a "Read next" paragraph."""
    paragraphs = [p for p in text.split("\n\n") if p.startswith("**Read next:**")]
    return [m.groups() for p in paragraphs for m in DOTTED.finditer(p)]


def test_the_tutorial_has_enough_runnable_blocks():
    blocks = python_blocks(TUTORIAL.read_text(encoding="utf-8"))
    assert len(blocks) >= 5
    assert all("assert" in source for _, source in blocks), "every block checks what its text claims"


def test_a_block_that_ends_inside_an_indented_block_ends_with_a_blank_line():
    """Pasted as it is, such a block leaves the prompt waiting on '...', and the next paste's first line
    is then read as part of it (a SyntaxError); the other tests press Enter after every block, so they
    cannot see this."""
    for line, source in python_blocks(TUTORIAL.read_text(encoding="utf-8")):
        last = source.rstrip("\n").split("\n")[-1]
        assert not last[:1].isspace() or source.endswith("\n\n"), f"docs/TUTORIAL.md:{line}: add a blank line"


class PromptConsole(code.InteractiveConsole):
    """The standard prompt's reader (``code.InteractiveConsole``) that records errors instead of printing
    them."""

    def __init__(self, namespace: dict):
        super().__init__(locals=namespace)
        self.errors = []

    def showsyntaxerror(self, filename=None, **kwargs):
        self.errors.append(repr(sys.exc_info()[1]))

    def showtraceback(self):
        self.errors.append(repr(sys.exc_info()[1]))


def paste_blocks(text: str, filename: str) -> dict:
    """Feed every python block of ``text`` to one prompt, line by line, then an empty line (Enter)
    after each block, as a student pasting them in order would; returns the namespace.

    A SyntaxError or any exception (a failed assert included) raises AssertionError naming the
    block's first line and the line of ``filename`` being typed.
    """
    namespace = {"__name__": "__console__"}
    console = PromptConsole(namespace)
    for first, source in python_blocks(text):
        for offset, line in enumerate(source.splitlines() + [""]):
            console.push(line)
            if console.errors:
                raise AssertionError(f"pasting the block at {filename}:{first} into python3 failed at line "
                                     f"{first + offset}: {console.errors[0]}")
    return namespace


MARK = "@@ end of block @@"     # printed after each block by the test (not by the tutorial), to split stdout
EXTRA_LINES = 20                # what a block may print beyond the output its text shows (a flood is
                                # hundreds)
TEXT_AFTER = re.compile(r"^```python\n.*?^```\s*\n+```text\n(.*?)^```", re.DOTALL | re.MULTILINE)


def shown_output_lines(text: str) -> list:
    """Per python block, the lines of the ```text block right after it (what the tutorial shows it
    prints), or 0."""
    shown = {m.start(): m.group(1).count("\n") for m in TEXT_AFTER.finditer(text)}
    return [shown.get(m.start(), 0) for m in BLOCK.finditer(text)]


def printed_lines(stdout: str) -> list:
    """Per block, the lines it printed (stdout split at MARK)."""
    return [part.strip("\n").count("\n") + 1 if part.strip() else 0 for part in stdout.split(MARK)[:-1]]


def paste_into_python3(text: str, marks: bool = False):
    """Every python block of ``text``, each followed by Enter, pasted into a real ``python3 -q -i`` through
    stdin in the repository root, in a clean environment as a student's shell has it (no PYTHONPATH);
    returns (the finished process, the lines of stderr that report an error, the CPU seconds it took).
    ``marks``: after each block the test prints MARK, so that what each block printed can be counted."""
    after = f"print({MARK!r})\n" if marks else ""
    stdin = "".join(source + "\n" + after for _, source in python_blocks(text))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "OPENBLAS_NUM_THREADS")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([sys.executable, "-q", "-i"], input=stdin, capture_output=True, text=True, cwd=ROOT,
                          env=env, timeout=300)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    errors = [line for line in done.stderr.splitlines() if "Traceback" in line or "Error" in line]
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return done, errors, cpu


def test_every_block_pastes_into_a_real_python3_prompt_in_order(monkeypatch):
    """The real prompt, once; where it reports an error, the same paste through the prompt's own reader in
    this process names the block and the line of docs/TUTORIAL.md."""
    text = TUTORIAL.read_text(encoding="utf-8")
    done, errors, cpu = paste_into_python3(text, marks=True)
    if done.returncode != 0 or errors:
        monkeypatch.chdir(ROOT)
        paste_blocks(text, "docs/TUTORIAL.md")               # raises, naming the block and the line
        pytest.fail("python3 reported (the in-process paste did not):\n" + "\n".join(errors[:10]))
    assert "alpha_h = 10, realistic plant" in done.stdout          # the last block ran
    stated = stated_cpu_s(text)
    assert cpu < CPU_MARGIN * stated, (f"the pasted tutorial took {cpu:.1f} s of CPU time; docs/TUTORIAL.md "
                                       f"says about {stated:.0f} s: measure it again and say so")
    blocks, printed, shown = python_blocks(text), printed_lines(done.stdout), shown_output_lines(text)
    assert len(printed) == len(blocks)
    floods = [f"docs/TUTORIAL.md:{line} printed {n} lines" for (line, _), n, s in zip(blocks, printed, shown)
              if n > s + EXTRA_LINES]
    assert not floods, ("a block floods the prompt (a bare call in a loop echoes its value?): "
                        + "; ".join(floods))


def stated_cpu_s(text: str) -> float:
    """The CPU seconds the tutorial says the whole paste takes ("about N s of CPU time"), stated once."""
    found = STATED_CPU.findall(text)
    assert len(found) == 1, f"docs/TUTORIAL.md should state the paste's CPU time once, found {found}"
    return float(found[0])


def test_the_stated_cpu_time_is_read_from_the_text():
    assert stated_cpu_s("runs (about 12 s of CPU time in all, measured)") == 12.0
    with pytest.raises(AssertionError, match="once"):
        stated_cpu_s("about seven seconds")


def test_the_line_count_sees_a_flood():
    flood = "```python\nfor i in range(30):\n    i\n\n```\n```python\nx = 1\n```\n"
    done, errors, _ = paste_into_python3(flood, marks=True)
    assert printed_lines(done.stdout) == [30, 0] and shown_output_lines(flood) == [0, 0]
    shown = "```python\nprint(1)\n```\n\n```text\n1\n```\n"
    assert shown_output_lines(shown) == [1]


def test_the_real_prompt_reports_what_the_tutorial_test_looks_for():
    """The errors paste_into_python3 must see: a top-level line right after an indented block, a failed
    assert."""
    done, errors, _ = paste_into_python3("```python\nfor i in range(2):\n    x = i\ny = x\n```\n")
    assert any("SyntaxError" in line for line in errors)
    done, errors, _ = paste_into_python3("```python\nx = 2\n```\n"
                                         "```python\nassert x == 3\nprint('on')\n```\n")
    assert any("AssertionError" in line for line in errors) and "on" in done.stdout   # the prompt goes on


def test_the_prompt_check_catches_what_a_script_run_does_not():
    # a top-level line right after a for block: fine in a script, a SyntaxError at the prompt
    missing_blank = "```python\nfor i in range(2):\n    x = i\ny = x\nassert y == 1\n```\n"
    assert run_as_a_script(missing_blank)["y"] == 1
    with pytest.raises(AssertionError, match=r"t\.md:2 .* line 4: SyntaxError"):
        paste_blocks(missing_blank, "t.md")
    # a blank line inside a def: the prompt ends the def there and the rest is an indentation error
    blank_inside = "```python\ndef f():\n    a = 1\n\n    return a\n\nassert f() == 1\n```\n"
    assert run_as_a_script(blank_inside)["f"]() == 1
    with pytest.raises(AssertionError, match=r"line 5: IndentationError"):
        paste_blocks(blank_inside, "t.md")


def run_as_a_script(text: str) -> dict:
    """Every python block of ``text`` executed in order in one namespace, as a script would (no prompt)."""
    namespace = {}
    for _, source in python_blocks(text):
        exec(source, namespace)
    return namespace


def test_a_later_block_sees_earlier_names_and_a_failing_block_names_its_line():
    assert paste_blocks("```python\nx = 2\n```\ntext\n```python\ny = x + 1\n```\n", "t.md")["y"] == 3
    with pytest.raises(AssertionError, match=r"t\.md:6 .* line 6: AssertionError"):
        paste_blocks("```python\nx = 2\n```\ntext\n```python\nassert x == 3\n```\n", "t.md")


def test_read_next_names_exist_and_are_public():
    names = read_next_names(TUTORIAL.read_text(encoding="utf-8"))
    assert len(names) >= 8
    for module_name, path in names:
        target = importlib.import_module(module_name)
        for part in path.split("."):
            assert not part.startswith("_"), f"{module_name}.{path}: send the reader to public names"
            assert hasattr(target, part), (f"docs/TUTORIAL.md points at {module_name}.{path}, "
                                           "which does not exist")
            target = getattr(target, part)


def test_the_block_finder_sees_blocks_and_only_python_ones():
    text = "a\n```python\nx = 1\n```\n```bash\nls\n```\n```python\ny = x\n```\n"
    assert python_blocks(text) == [(3, "x = 1\n"), (9, "y = x\n")]


PAPER_TO_CODE = ROOT / "docs" / "PAPER_TO_CODE.md"
NAME = re.compile(r"\b(" + "|".join(MODULES) + r")\.([A-Za-z_][\w]*(?:\.[A-Za-z_]\w*)*)")
INSTANCE_NAME = re.compile(r"\blearner\.([A-Za-z_]\w*)")   # an attribute only an agents.Learner instance has


@pytest.mark.parametrize("document, at_least", [(PAPER_TO_CODE, 60), (ROOT / "README.md", 20),
                                                (ROOT / "docs" / "DEVIATIONS.md", 10)])
def test_every_name_the_symbol_table_the_readme_and_the_deviations_cite_exists(document, at_least):
    """docs/PAPER_TO_CODE.md maps the paper's symbols and three algorithms to names, README's "Reading the
    code next to the paper" and the deviations point at them; each must exist."""
    text = document.read_text(encoding="utf-8")
    cited = {(m.group(1), m.group(2)) for m in NAME.finditer(text) if not m.group(2).endswith(("md", "py"))}
    assert len(cited) >= at_least
    missing = unresolved(text)
    assert not missing, f"{document.name} cites names that do not resolve as written: {missing}"


def unresolved(text: str) -> list:
    """The names ``text`` cites that do not resolve as written: a ``module.a.b`` by import and getattr (so
    ``agents.Learner.critic``, which only an instance has, does not), a ``learner.a`` on a freshly made
    learner of a small DMPO preset."""
    missing = []
    for module_name, path in sorted({m.groups() for m in NAME.finditer(text)}):
        if path.endswith(("md", "py")):
            continue
        target = importlib.import_module(module_name)
        for part in path.split("."):
            if not hasattr(target, part):
                missing.append(f"{module_name}.{path}")
                break
            target = getattr(target, part)
    agents = importlib.import_module("agents")
    learner = agents.make_learner("dmpo", 3, 2, critic_hidden=(8,), policy_hidden=(8,), batch_size=16,
                                  replay_size=100, min_replay=16)
    missing += [f"learner.{name}" for name in sorted(set(INSTANCE_NAME.findall(text)))
                if not hasattr(learner, name)]
    return missing


def test_the_symbol_table_writes_instance_attributes_on_an_instance():
    """PAPER_TO_CODE writes the learner's networks as ``learner.critic`` (an instance's), and the check
    refuses them written on the class."""
    text = PAPER_TO_CODE.read_text(encoding="utf-8")
    assert {"critic", "policy", "critic_target", "atoms"} <= set(INSTANCE_NAME.findall(text))
    assert unresolved("`agents.Learner.critic`, `learner.no_such_net`, `agents.Learner.update`") == [
        "agents.Learner.critic", "learner.no_such_net"]


FIGURE_FILE = re.compile(r"\bfig\d+_\w+?\.png")


def figure_list(text: str) -> list:
    """The figure files named in the tutorial's bullet of what ``reproduce.py`` writes (the bullet that cites
    ``figures.FIGURES``), in order."""
    bullets = [b.split("\n\n")[0] for b in re.split(r"\n(?=\* )", text)]
    bullets = [b for b in bullets if b.startswith("* ") and "`figures.FIGURES`" in b]
    assert len(bullets) == 1, "docs/TUTORIAL.md lists the run's figures in one bullet citing figures.FIGURES"
    return FIGURE_FILE.findall(bullets[0])


def test_the_tutorial_lists_the_figures_the_run_writes():
    """The list of what ``python reproduce.py`` writes names every figure of figures.FIGURES, in its order
    and as ``figures.draw_figures`` names the file; every other figure file the tutorial names is one of
    them (docs/figures/ holds copies under the same names)."""
    figures = importlib.import_module("figures")
    written = [f"{name}_{spec.file}.png" for name, spec in figures.FIGURES.items()]
    text = TUTORIAL.read_text(encoding="utf-8")
    assert figure_list(text) == written
    assert set(FIGURE_FILE.findall(text)) <= set(written)


def test_the_figure_list_check_sees_a_missing_figure():
    text = "* the figures of `figures.FIGURES`: `fig1_a.png` and `fig2_b.png`;\n* `results.json`\n"
    assert figure_list(text) == ["fig1_a.png", "fig2_b.png"]
    assert figure_list(text.replace(" and `fig2_b.png`", "")) == ["fig1_a.png"]


RUN_TIME = re.compile(r"(\d+)\s*[-\u2013]\s*(\d+) minutes")


def test_the_tutorial_states_the_run_time_the_readme_measured():
    """The run time of ``python reproduce.py`` has one source, README's first statement of it; the
    tutorial repeats it (same range) and says whose it is."""
    readme = RUN_TIME.search((ROOT / "README.md").read_text(encoding="utf-8"))
    assert readme, "README.md states the run's time as 'N-M minutes'"
    text = TUTORIAL.read_text(encoding="utf-8")
    stated = [m.groups() for m in RUN_TIME.finditer(text)]
    assert stated == [readme.groups()], (f"docs/TUTORIAL.md states {stated} minutes for the run, README.md "
                                         f"{readme.groups()}")
