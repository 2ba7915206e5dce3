"""The agenda's task-path globs are the automata's: one matcher, the same rejections."""

from __future__ import annotations

import pytest

from roll_cli.automata import compile_task_path
from roll_cli.behaviour import glob_match

BAD = ["", "/", "  ", "//", "a//b", "/a//b", "a/**b/c", "/x**/y", "/a/b**"]


@pytest.mark.parametrize("pattern", BAD)
def test_the_agenda_rejects_what_the_spec_rejects(pattern: str) -> None:
    with pytest.raises(ValueError) as spec_err:
        compile_task_path(pattern)
    with pytest.raises(ValueError) as agenda_err:
        glob_match(pattern, "/a/b")
    assert str(agenda_err.value) == str(spec_err.value)


@pytest.mark.parametrize(("pattern", "path", "hit"), [
    (" /a/b ", "/a/b", True),  # white space around a pattern is ignored by both
    ("b", "/a/b", True),
    ("/b", "/a/b", False),
    ("/a/**/c", "/a/c", True),
    ("/a/?", "/a/bb", False),
])
def test_the_agenda_matches_as_the_spec_does(pattern: str, path: str, hit: bool) -> None:
    assert glob_match(pattern, path) is hit
    assert bool(compile_task_path(pattern).match(path)) is hit
