"""The README cannot rot: every command and code block in it is run here.

Rules, kept explicit and narrow:
- Every line of a ```sh block is a command (a trailing backslash continues
  it; a line starting with # is a comment). A trailing "# exit N" comment
  gives the expected exit status (default 0).
- A command starting with ``thermoopt`` or ``python`` is run with bash in a
  fresh temporary directory holding a copy of problems/ and examples/, with
  this interpreter's bin directory first on PATH (so ``thermoopt`` and
  ``python`` are the installed ones). It must exit as expected, print no
  traceback, and leave every file it names with --plot, --out or > behind.
- Skipped, and only these: the fresh-machine lines starting ``python3 -m venv``
  (they create a venv and install; ``.ci/run`` runs them verbatim).
- Any other command fails this test: the README would show something untested.
- Every ```python block is executed in the same kind of directory.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BIN = Path(sys.executable).parent
SKIP_PREFIX = "python3 -m venv "  # the install lines; .ci/run runs them
RUN_PREFIXES = ("thermoopt", "python")


def blocks(language: str) -> list[str]:
    """The bodies of the README's fenced blocks in ``language``."""
    return re.findall(rf"^```{language}\n(.*?)^```", README.read_text(), flags=re.M | re.S)


def commands() -> list[str]:
    out = []
    for body in blocks("sh"):
        pending = ""
        for line in body.splitlines():
            line = pending + line.strip()
            pending = ""
            if line.endswith("\\"):
                pending = line[:-1] + " "
                continue
            if line and not line.startswith("#"):
                out.append(line)
    return out


def split_expectation(command: str) -> tuple[str, int]:
    m = re.search(r"\s+#\s*exit\s+(\d+)\s*$", command)
    if m:
        return command[: m.start()], int(m.group(1))
    return re.sub(r"\s+#.*$", "", command), 0


def outputs(command: str) -> list[str]:
    return re.findall(r"(?:--plot|--out|>)\s+(\S+)", command)


@pytest.fixture
def workdir(tmp_path):
    for folder in ("problems", "examples", "benchmarks"):
        if (ROOT / folder).is_dir():
            shutil.copytree(ROOT / folder, tmp_path / folder)
    return tmp_path


ALL = commands()
RUN = [c for c in ALL if not c.startswith(SKIP_PREFIX)]


def test_every_sh_command_is_covered():
    uncovered = [c for c in RUN if not c.startswith(RUN_PREFIXES)]
    assert not uncovered, f"README sh commands that no test runs: {uncovered}"
    assert len(RUN) >= 5


def test_the_two_fresh_machine_commands():
    """Exactly what .ci/run extracts: two install lines, one running the quickstart, one the tests."""
    fresh = [c for c in ALL if c.startswith(SKIP_PREFIX)]
    assert len(fresh) == 2, fresh
    main_cmd, test_cmd = sorted(fresh, key=lambda c: "pytest" in c)
    assert "pip install . " in main_cmd and "thermoopt solve problems/quickstart.toml" in main_cmd
    assert "pip install '.[test]'" in test_cmd and test_cmd.endswith("python -m pytest")
    assert os.access(ROOT / ".ci" / "run", os.X_OK)


@pytest.mark.parametrize("command", RUN, ids=[c[:60] for c in RUN])
def test_sh_command(command, workdir):
    cmd, expected = split_expectation(command)
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="Agg")
    p = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=workdir, env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == expected, f"{cmd}\nexit {p.returncode}\nstdout:\n{p.stdout}\nstderr:\n{p.stderr}"
    assert "Traceback" not in p.stderr, p.stderr
    if expected:
        assert p.stderr.strip().count("\n") == 0, f"expected one line on stderr:\n{p.stderr}"
    for name in outputs(cmd):
        target = workdir / name
        if name.endswith("/"):  # an output folder (thermoopt study --out DIR/): it must hold files
            assert target.is_dir() and any(p.stat().st_size > 0 for p in target.iterdir()), f"{cmd} wrote nothing in {name}"
        else:
            assert target.is_file() and target.stat().st_size > 0, f"{cmd} did not write {name}"


@pytest.mark.parametrize("index", range(len(blocks("python"))))
def test_python_block(index, workdir, monkeypatch):
    code = blocks("python")[index]
    monkeypatch.chdir(workdir)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, f"README.md python block {index + 1}", "exec"), {"__name__": "__readme__"})
    assert out.getvalue()


DOC_MARK = "<!-- run by tests/test_readme.py -->"


def doc_blocks() -> list[tuple[str, str]]:
    """(file, code) of every python block in docs/*.md marked to be run (DOC_MARK on the line before)."""
    out = []
    for doc in sorted((ROOT / "docs").glob("*.md")):
        for code in re.findall(rf"^{re.escape(DOC_MARK)}\n```python\n(.*?)^```", doc.read_text(), flags=re.M | re.S):
            out.append((doc.name, code))
    return out


@pytest.mark.parametrize("doc,code", doc_blocks(), ids=[f"{d}-{i}" for i, (d, _) in enumerate(doc_blocks())])
def test_doc_python_block(doc, code, workdir, monkeypatch):
    monkeypatch.chdir(workdir)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, f"docs/{doc} python block", "exec"), {"__name__": "__doc__"})
    assert out.getvalue()


def test_some_doc_blocks_are_run():
    assert any(d == "sweeps.md" for d, _ in doc_blocks())


def test_examples_quickstart(workdir, monkeypatch):
    monkeypatch.chdir(workdir)
    monkeypatch.setattr(sys, "argv", ["quickstart.py", str(workdir / "out")])
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        runpy.run_path(str(workdir / "examples" / "quickstart.py"), run_name="__main__")
    assert "force  F" in out.getvalue()
    assert (workdir / "out" / "quickstart.png").stat().st_size > 0
    assert (workdir / "out" / "quickstart.json").stat().st_size > 0


# ------------------------------------------------------------------ content that must stay true
SECTIONS = ["## Install and run", "## Python quickstart", "## Command line", "## Scene files", "## Methods",
            "## Model, assumptions and validity", "## Differences from the paper", "## Studies",
            "## Fitting parameters", "## Sweeps", "## Speed and accuracy"]


def test_sections_and_picture():
    text = README.read_text()
    positions = [text.find(s + "\n") for s in SECTIONS]
    assert all(p >= 0 for p in positions), [s for s, p in zip(SECTIONS, positions) if p < 0]
    assert positions == sorted(positions)
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert images and all((ROOT / img).is_file() for img in images)


def test_scene_table_lists_every_key():
    from thermoopt.scene import SCHEMA

    text = README.read_text()
    for table, keys in SCHEMA.items():
        for key in keys or ():
            assert f"`{table}.{key}`" in text, f"README's scene table lacks {table}.{key}"
    assert "`sweep`" in text


def test_methods_section_matches_the_code():
    from thermoopt import methods
    from thermoopt.scene import METHODS, SOLVE_DEFAULTS

    text = README.read_text()
    section = text[text.find("## Methods"): text.find("## Model, assumptions")]
    for name in METHODS:
        assert f"`{name}`" in section
    assert f"N <= {methods.AUTO_NEWTON_MAX_N}" in section
    assert f"default {SOLVE_DEFAULTS['validity']}" in text
