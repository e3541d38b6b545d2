"""README: the Python example runs as written, and the two set-up commands are the ones CI uses."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_examples_run(capsys):
    """Every ```python block of README.md executes and prints the estimate."""
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no Python example"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})
    assert "heading" in capsys.readouterr().out


def test_ci_runs_readme_test_command():
    """.ci/run installs the way README says and runs README's pytest command."""
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install -e '.[test]'" in readme and "pip install -e '.[test]'" in ci
    assert "python -m pytest -q" in readme and "python -m pytest -q" in ci
