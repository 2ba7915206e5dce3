"""A warning roll issues reaches the user as one ``warning:`` line, not Python's two-line
``FutureWarning`` form with a source line (regression: the deprecated ``perception_pose``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from roll_cli.data import shipped_root

OLD_KEY = "    perception_pose: 0.005  # m, std of perceived object positions\n"


def test_deprecated_layout_key_is_one_warning_line(tmp_path: Path) -> None:
    text = (shipped_root() / "worlds" / "kitchen.yaml").read_text()
    anchor = "perception_miss:"
    assert anchor in text
    lines = text.splitlines(keepends=True)
    i = next(k for k, ln in enumerate(lines) if anchor in ln)
    lines.insert(i + 1, OLD_KEY)  # an old copy of the shipped kitchen still has the key
    (tmp_path / "worlds").mkdir()
    (tmp_path / "worlds" / "kitchen.yaml").write_text("".join(lines).replace("urdf: ../robots/b21.urdf", "urdf: b21"))
    p = subprocess.run([sys.executable, "-m", "roll_cli", "world", "show", "--world", "worlds/kitchen.yaml",
                        "--out", "map.png"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env={"COLUMNS": "200", "PATH": "/usr/bin:/bin"})
    assert p.returncode == 0, p.stderr
    assert "FutureWarning" not in p.stderr and "warnings.warn" not in p.stderr
    warn = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(warn) == 1 and warn[0].startswith("warning: worlds/kitchen.yaml:"), p.stderr
    assert "perception_pose is deprecated" in warn[0]
