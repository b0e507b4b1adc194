"""docs/packings.md cannot rot: its sh commands and python blocks are run here, in order, in one folder.

The rules of tests/test_readme.py: a ``thermoopt`` command runs with this
interpreter's bin first on PATH and must exit as its ``# exit N`` comment says
(default 0), print no traceback and leave the file it names with --out.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import runpy
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "packings.md"
BIN = Path(sys.executable).parent


def blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", DOC.read_text(), flags=re.M | re.S)


def test_doc_has_commands_and_code():
    assert blocks("sh") and len(blocks("python")) >= 2


def test_doc_commands_then_code_run(tmp_path, monkeypatch):
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    for body in blocks("sh"):
        for line in filter(None, (raw.strip() for raw in body.splitlines())):
            assert line.startswith("thermoopt "), line
            m = re.search(r"\s+#\s*exit\s+(\d+)\s*$", line)
            command, expected = (line[: m.start()], int(m.group(1))) if m else (line, 0)
            done = subprocess.run(["bash", "-c", command], cwd=tmp_path, env=env, capture_output=True, text=True,
                                  timeout=300)
            assert done.returncode == expected, (command, done.stderr)
            assert "Traceback" not in done.stderr
            if expected == 0:
                for out in re.findall(r"--out\s+(\S+)", command):
                    assert (tmp_path / out).is_file(), out
    monkeypatch.chdir(tmp_path)
    for k, body in enumerate(blocks("python")):
        script = tmp_path / f"block{k}.py"
        script.write_text(body)
        with contextlib.redirect_stdout(io.StringIO()):
            runpy.run_path(str(script), run_name="__main__")
    for name in ("bed.vtu", "bed.png", "dist.png"):
        assert (tmp_path / name).stat().st_size > 0
