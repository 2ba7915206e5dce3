"""``roll experiment figure7``'s options: seed ranges, ``--world`` passed to every stage,
a report header that reproduces the whole command, and the exit code when a claim
fails (0, or 1 with ``--strict``)."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.core.errors import SpecError
from roll_cli.evaluation.figure7 import Claim
from roll_cli.stages import experiment
from roll_cli.stages.experiment import Figure7Result, figure7_command, format_seeds, parse_seeds

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "data" / "worlds" / "kitchen_small.yaml"
runner = CliRunner()


@pytest.mark.parametrize("text, seeds", [
    ("1-10", list(range(1, 11))),
    ("1,3,5-7", [1, 3, 5, 6, 7]),
    ("2", [2]),
    (" 3 , 1-2 ,", [3, 1, 2]),  # the order given; blanks around commas are fine
    ("1-3,2-4", [1, 2, 3, 4]),  # each seed once
    ("0-0", [0]),
])
def test_seed_lists_and_ranges(text: str, seeds: list[int]) -> None:
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text, words", [
    ("", "names no seed"),
    ("a", "is not a seed or a range"),
    ("-1", "is not a seed or a range"),
    ("1-", "is not a seed or a range"),
    ("5-3", "runs backwards"),
    ("0-5000", "more than 1000 seeds"),
    ("99999999999", "is not a seed or a range"),
    ("2000000000", "larger than"),
])
def test_bad_seeds_are_refused(text: str, words: str) -> None:
    with pytest.raises(SpecError, match=words):
        parse_seeds(text)


def test_bad_seeds_exit_2_before_any_work(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = runner.invoke(app, ["experiment", "figure7", "--seeds", "3-1", "--out", str(out)])
    assert r.exit_code == 2 and "runs backwards" in r.stderr
    assert not out.exists()


def test_format_seeds_is_read_back_by_parse_seeds() -> None:
    for seeds in ([1, 2, 3], [1, 2, 3, 7], [5, 1, 2], [1, 2], list(range(10)) + [20, 21, 22, 30]):
        assert parse_seeds(format_seeds(seeds)) == seeds
    assert format_seeds([1, 2, 3, 7]) == "1-3,7" and format_seeds([1, 2]) == "1,2"


def test_the_command_names_every_flag() -> None:
    default = figure7_command([1, 2, 3], iterations=30, switch_at=15, artificial=30, jobs=2)
    assert default == ("roll experiment figure7 --seeds 1-3 --iterations 30 --switch-at 15 --artificial 30 "
                       "--jobs 2")
    full = figure7_command([1, 4], iterations=2, switch_at=1, artificial=5, jobs=1, world="my worlds/k.yaml",
                           out=Path("res"), strict=True)
    assert shlex.split(full)[3:] == ["--seeds", "1,4", "--iterations", "2", "--switch-at", "1", "--artificial", "5",
                                     "--jobs", "1", "--world", "my worlds/k.yaml", "--out", "res", "--strict"]


def _fake_result(tmp_path: Path, passed: bool) -> Figure7Result:
    claims = [Claim(number=1, text="natural about programmed", passed=True, measured="1.0 s vs 1.1 s"),
              Claim(number=2, text="artificial clearly worse", passed=passed, measured="ratio 1.08")]
    return Figure7Result(rows=[], claims=claims, out=tmp_path, wall_s=1.0, seeds=[1], command="roll experiment")


@pytest.mark.parametrize("passed, strict, code", [(True, False, 0), (False, False, 0), (True, True, 0),
                                                  (False, True, 1)])
def test_exit_code_when_a_claim_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, passed: bool, strict: bool,
                                      code: int) -> None:
    got: dict[str, object] = {}

    def fake(seeds: list[int], **kwargs: object) -> Figure7Result:
        got.update(kwargs, seeds=seeds)
        return _fake_result(tmp_path, passed)

    monkeypatch.setattr(experiment, "figure7", fake)
    args = ["experiment", "figure7", "--seeds", "1-3,7", "--world", "toy", "--out", str(tmp_path), "--json"]
    r = runner.invoke(app, args + (["--strict"] if strict else []))
    assert r.exit_code == code, r.output
    assert got["seeds"] == [1, 2, 3, 7] and got["world"] == "toy" and got["strict"] is strict


def test_a_run_in_another_world_reports_its_whole_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two iterations in the small kitchen: every stage ran there, and report.md's
    command line, run again, would do the same."""
    from roll_cli.store import open_store

    monkeypatch.chdir(tmp_path)  # the shipped plans and specs are found from anywhere
    monkeypatch.delenv("ROLL_STORE", raising=False)
    out = tmp_path / "f7"
    args = ["experiment", "figure7", "--seeds", "1", "--iterations", "2", "--switch-at", "1", "--artificial", "5",
            "--jobs", "1", "--world", str(SMALL), "--out", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output  # some claims cannot hold after two iterations: still exit 0
    report = (out / "report.md").read_text()
    header = report.splitlines()[2]
    assert header.startswith("`roll experiment figure7 ")
    assert shlex.split(header.split("`")[1])[1:] == ["experiment", "figure7", *args[2:]]
    assert "Exit code: 0" in report and "--strict" in report
    with open_store(str(experiment.seed_store(out, 1)), readonly=True) as s:
        runs = s.runs()
    assert {r.world for r in runs} == {"kitchen-small"}
    assert {r.command for r in runs} == {"experiment"}
    # natural, artificial and evaluation run per iteration, and at iteration 2 (the first
    # after the switch) the second reading's evaluation run, before the natural one
    assert len(runs) == 2 * 3 + 1
    evals = [r for r in runs if r.seed == 10_000 + 2000 + 2]
    assert len(evals) == 2 and {r.plan for r in evals} == {"cook-pasta"}
    second = (out / "second-reading.csv").read_text().splitlines()
    assert second[0] == "seed,iteration,plan,predictor,n_train,mae_s" and len(second) == 1 + 3
    assert all(line.startswith("1,2,cook-pasta,") for line in second[1:])
    assert "## Claim 3, second reading (not the protocol's figure)" in report
    assert "the same run as the protocol's evaluation run" in report  # the replay was exact


def _robust_result(tmp_path: Path) -> Figure7Result:
    from roll_cli.evaluation.figure7 import ARTIFICIAL, NATURAL, PROGRAMMED, Row, check_claims, second_reading
    from roll_cli.evaluation.robustness import robustness

    rows, second = [], []
    for seed, art in ((1, 1.1), (2, 2.0), (3, 1.6)):
        nat = [3.0] * 10 + [1.0] * 5 + [0.5] + [2.0] * 9 + [0.8] * 5
        for i in range(1, 31):
            plan = "set-the-table" if i <= 15 else "cook-pasta"
            rows += [Row(seed, i, plan, PROGRAMMED, 0, 1.0), Row(seed, i, plan, NATURAL, 7 * i, nat[i - 1]),
                     Row(seed, i, plan, ARTIFICIAL, 30 * i, art)]
        second += [Row(seed, 16, "cook-pasta", NATURAL, 105, 2.5 * seed)]
    return Figure7Result(rows=rows, claims=check_claims(rows), out=tmp_path, wall_s=1.0, seeds=[1, 2, 3],
                         command="roll experiment", second_rows=second, second=second_reading(rows, second),
                         robustness=robustness(rows, second))


def test_several_seeds_print_the_robustness_table_in_80_columns(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(experiment, "figure7", lambda seeds, **kw: _robust_result(tmp_path))
    r = runner.invoke(app, ["experiment", "figure7", "--seeds", "1-3", "--out", str(tmp_path)],
                      env={"COLUMNS": "80"})
    assert r.exit_code == 0, r.output
    assert "robustness over 3 seeds" in r.output and "3b" in r.output
    assert "2 of 3" in r.output  # claim 2 fails on seed 1 (ratio 1.1)
    assert max(len(line) for line in r.output.splitlines()) <= 80


def test_json_carries_robustness_and_the_second_reading(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    monkeypatch.setattr(experiment, "figure7", lambda seeds, **kw: _robust_result(tmp_path))
    r = runner.invoke(app, ["experiment", "figure7", "--seeds", "1-3", "--out", str(tmp_path), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    c2 = next(c for c in data["robustness"] if c["claim"] == "2")
    assert (c2["holds"], c2["seeds"], c2["failed_seeds"]) == (2, 3, [1]) and c2["confidence"] == 0.9
    assert c2["ci"][0] <= c2["pooled_ratio"] <= c2["ci"][1]
    assert data["second_reading"]["claim"] == "3b" and data["second_reading"]["pass"] is True
    assert [c["claim"] for c in data["robustness"]][-1] == "3b"
