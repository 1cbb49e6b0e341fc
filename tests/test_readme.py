"""The README's Python example and the user-loop guide page's example run as written and do what
they say (docs that stay true)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
USER_LOOP_GUIDE = ROOT / "docs" / "guide" / "user-loop.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_python_example_runs_and_tracks(tmp_path):
    blocks = python_blocks(README.read_text())
    assert blocks, "README.md has no ```python block"
    script = tmp_path / "example.py"
    script.write_text(blocks[0])
    completed = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                               text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    match = re.search(r"within 1 mm after ([0-9.]+) s; V2 never rose: (\w+)", completed.stdout)
    assert match, completed.stdout
    assert float(match.group(1)) < 8.0  # ABTTC reaches 1 mm within the 8 s simulated
    assert match.group(2) == "True"
    assert (tmp_path / "log_abttc.npz").is_file()


def test_readme_user_loop_example_runs_and_tracks(tmp_path):
    """The OnlineController example: a plain 1 kHz loop that tracks and checkpoints."""
    blocks = python_blocks(USER_LOOP_GUIDE.read_text())
    assert blocks, "docs/guide/user-loop.md lost its OnlineController example"
    script = tmp_path / "loop.py"
    script.write_text(blocks[0])
    completed = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                               text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    match = re.search(r"error ([0-9.]+) mm; tool tip z estimate ([0-9.]+) m \(started at "
                      r"([0-9.]+), true ([0-9.]+)\)", completed.stdout)
    assert match, completed.stdout
    error, estimate, start, true = (float(v) for v in match.groups())
    assert error < 2.0  # started 30 mm off the path, on it after the 1 s blend
    assert abs(estimate - true) < 0.5 * abs(start - true)  # the unknown tool is being learnt
    assert (tmp_path / "abttc_checkpoint.json").is_file()
