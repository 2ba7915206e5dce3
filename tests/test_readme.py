"""The README stays true: its pipeline block runs verbatim, and prints what it shows.

The block after ``<!-- pipeline -->`` in README.md is run as it is, with ``bash -e``, in an
empty temporary directory, with the venv's ``roll`` first on ``PATH`` (no ``ROLL_STORE``,
so the store is the default one inside the new project). The prediction errors shown in
the block after ``<!-- pipeline-output -->`` must be the ones the run prints.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PIPELINE = "<!-- pipeline -->"
OUTPUT = "<!-- pipeline-output -->"
#: A row of `roll evaluate`'s table: predictor, n, MAE, RMSE (whatever the borders are).
SCORE_ROW = re.compile(r"^\W*([A-Za-z_]\w*)\W+(\d+)\W+(\d+\.\d+)\W+(\d+\.\d+)\W*$")


def fenced_after(marker: str, text: str | None = None) -> tuple[str, list[str]]:
    """The info string and the lines of the first fenced block after ``marker``."""
    text = README.read_text(encoding="utf-8") if text is None else text
    assert text.count(marker) == 1, f"README.md must hold {marker} exactly once"
    lines = text[text.index(marker) + len(marker):].splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.strip())
    fence = lines[start]
    assert fence.startswith("```"), f"{marker} must be followed by a fenced block, got {fence!r}"
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("```"))
    return fence[3:].strip(), lines[start + 1:end]


def score_rows(lines: list[str]) -> list[tuple[str, int, str, str]]:
    """The (predictor, n, MAE, RMSE) rows among ``lines``, numbers as printed."""
    out = []
    for ln in lines:
        m = SCORE_ROW.match(ln)
        if m:
            out.append((m[1], int(m[2]), m[3], m[4]))
    return out


def test_readme_pipeline_block_is_a_bash_block_that_starts_a_project() -> None:
    lang, lines = fenced_after(PIPELINE)
    assert lang == "bash"
    commands = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    assert commands[0].split("#")[0].strip() == "roll init proj && cd proj"
    assert all(c.startswith("roll ") for c in commands), commands
    assert any(c.startswith("roll evaluate ") for c in commands)
    _, shown = fenced_after(OUTPUT)
    assert len(score_rows(shown)) >= 2, shown


def test_score_rows_read_a_rich_table() -> None:
    table = ["┃ predictor   ┃ n ┃ MAE (s) ┃ RMSE (s) ┃", "│ navigation_time  │ 7 │ 1.960   │ 4.841    │",
             "| programmed | 12 | 0.5 | 1.25 |", "│ watermark │ 22 │"]
    assert score_rows(table) == [("navigation_time", 7, "1.960", "4.841"), ("programmed", 12, "0.5", "1.25")]


@pytest.mark.timeout(600)
def test_readme_pipeline_runs_verbatim_and_prints_what_the_readme_shows(tmp_path: Path) -> None:
    _, lines = fenced_after(PIPELINE)
    script = tmp_path / "pipeline.sh"
    script.write_text("\n".join(lines) + "\n", encoding="utf-8")
    work = tmp_path / "empty"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROLL_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["COLUMNS"] = "80"
    res = subprocess.run(["bash", "-e", str(script)], cwd=work, env=env, capture_output=True, text=True,
                         timeout=540, check=False)
    assert res.returncode == 0, f"exit {res.returncode}\n--- stdout\n{res.stdout[-3000:]}\n--- stderr\n{res.stderr[-3000:]}"
    assert (work / "proj" / "data" / "roll.db").is_file()  # the default store, inside the project
    _, shown = fenced_after(OUTPUT)
    assert score_rows(res.stdout.splitlines()) == score_rows(shown), res.stdout
