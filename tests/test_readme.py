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
LOOK = "<!-- look -->"
RAY = "<!-- ray -->"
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
    _, look = fenced_after(LOOK)  # runs after the pipeline, in the same project
    script = tmp_path / "pipeline.sh"
    script.write_text("\n".join([*lines, "echo '--- look'", *look]) + "\n", encoding="utf-8")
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
    before, after = res.stdout.split("--- look", 1)
    assert score_rows(before.splitlines()) == score_rows(shown), res.stdout
    proj = work / "proj"
    assert "answered by model navigation_time v1 (pinned)" in " ".join(after.split()), after
    assert (proj / "report" / "index.html").is_file() and (proj / "report" / "runs").is_dir()
    assert (proj / "run1.mcap").stat().st_size > 0
    # the run after the pin used v1 because it was pinned, and the store says so
    shown_run = subprocess.run(["roll", "store", "show", "--json", _last_run_id(proj, env)], cwd=proj, env=env,
                               capture_output=True, text=True, check=True)
    import json

    models = json.loads(shown_run.stdout)["models"]
    assert [(m["model"], m["version"], m["chosen"]) for m in models] == [("navigation_time", 1, "pinned")], models


def _last_run_id(proj: Path, env: dict[str, str]) -> str:
    import json

    out = subprocess.run(["roll", "store", "runs", "--json", "--limit", "1"], cwd=proj, env=env,
                         capture_output=True, text=True, check=True).stdout
    rows = json.loads(out)
    rows = rows["runs"] if isinstance(rows, dict) else rows
    return str(rows[0]["id"])


def test_readme_ray_campaign_is_three_lines_of_real_options() -> None:
    """The README's Ray campaign: three lines, and every option it gives is one the command has
    (parsed by the real CLI, nothing run)."""
    import shlex

    import click
    import typer

    from roll_cli.cli.app import app

    lang, lines = fenced_after(RAY)
    assert lang == "bash" and len([ln for ln in lines if ln.strip()]) == 3, lines
    root = typer.main.get_command(app)
    for ln in lines:
        words = shlex.split(ln.split("  #")[0])
        if words[0] != "roll":
            continue
        cmd, rest = root, words[1:]
        while isinstance(cmd, click.Group):
            cmd, rest = cmd.commands[rest[0]], rest[1:]
        ctx = cmd.make_context(" ".join(words[:2]), rest, resilient_parsing=False)
        assert ctx.params, ln
    assert "--executor ray" in "\n".join(lines)
