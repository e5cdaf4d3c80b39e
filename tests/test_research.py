"""Every script under research/ (Python and shell) compiles and answers --help: exit 0, a usage, no work."""
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted((ROOT / "research").rglob("*.py"))
SHELL = sorted((ROOT / "research").rglob("*.sh"))


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT / "research"))


@pytest.mark.parametrize("path", SCRIPTS, ids=_name)
def test_python_script_answers_help(path, monkeypatch, capsys):
    compile(path.read_text(), str(path), "exec")
    monkeypatch.syspath_prepend(str(path.parent))
    monkeypatch.setattr(sys, "argv", [str(path), "--help"])
    with pytest.raises(SystemExit) as exit_:
        runpy.run_path(str(path), run_name="__main__")
    assert exit_.value.code == 0
    assert "usage" in capsys.readouterr().out


@pytest.mark.parametrize("path", SHELL, ids=_name)
def test_shell_script_answers_help(path):
    syntax = subprocess.run(["bash", "-n", str(path)], capture_output=True, text=True, timeout=60)
    assert syntax.returncode == 0, syntax.stderr
    done = subprocess.run(["bash", str(path), "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip()
