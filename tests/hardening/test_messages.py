"""A refused command prints its one error line and nothing else (issue 12, defect 14)."""

from __future__ import annotations

from pathlib import Path

from tests.hardening.helpers import counts, make_project, roll_proc


def test_collect_with_a_bad_argument_prints_no_progress(tmp_path: Path) -> None:
    """``collect`` checks the plan's arguments before it draws a progress bar."""
    proj = make_project(tmp_path)
    for bad in ("{no_such_arg: 1}", "{n: }x"):
        res = roll_proc(["collect", "--spec", str(proj.spec), "--plan", str(proj.plan), "--world", "toy",
                         "--store", str(proj.db), "--args", bad], cwd=tmp_path)
        assert res.returncode == 2, res.stderr
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error:"), res.stderr
        assert "collecting" not in res.stderr + res.stdout
        assert counts(proj.db).get("runs", 0) == 0
