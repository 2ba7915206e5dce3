"""Issue 17, part 4: behaviour models and the agenda, calibrated.

* the default chain of a model is chosen by a held-out calibration check (a plan that
  always runs the same modes is simulated by its observed sequences, not by a
  first-order chain whose spread is geometric);
* calibration is reported with its n, and KS is refused below 5 activations;
* a duration fit rejected by its own KS test is marked and never sampled from;
* the agenda counts identical runs once, and its spec names are unique.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from roll_cli.behaviour import Activation, analyse, calibration, learn_phha, simulate, to_dot, to_mermaid
from roll_cli.behaviour import agenda as agenda_mod
from roll_cli.behaviour import stats as st
from roll_cli.behaviour.agenda import TaskObs
from roll_cli.cli.app import app
from tests.behaviour.conftest import ROOT

runner = CliRunner()


# ------------------------------------------------------------------ the default chain

def _plan_like(runs: int, seed: int = 0) -> list[Activation]:
    """One root activation per run that always visits nav, grip, nav, release (x3): the
    mode sequence is fixed, only the durations vary (like set-the-table)."""
    rng = np.random.default_rng(seed)
    roots = []
    for r in range(runs):
        t, kids = 0.0, []
        for k, mode in enumerate(["nav", "grip", "nav", "release"] * 3):
            d = float(rng.uniform(2.0, 4.0))
            kids.append(Activation(f"plan/{mode}", t, t + d, "succeeded", id=k, run_id=r))
            t += d
        roots.append(Activation("plan", 0.0, t + 1.0, "succeeded", children=tuple(kids), id=100, run_id=r))
    return roots


def test_the_default_chain_is_chosen_by_a_held_out_check() -> None:
    model = learn_phha(_plan_like(6), "plan")
    rec = model["chain"]
    assert rec["checked"] and rec["default"] == "sequences" and rec["units"] == "runs" and rec["n"] == 6
    assert rec["crps"]["sequences"] < rec["crps"]["markov"]
    res = simulate(model, 4000, seed=1)  # the default: the model's choice
    assert res["chain"] == "sequences" and "held-out" in res["chain_reason"]
    true_sd = float(np.std([a.t_end - a.t_begin for a in _plan_like(200, seed=9)], ddof=1))
    assert res["duration"]["sd"] < 2 * true_sd
    assert simulate(model, 4000, seed=1, chain="markov")["duration"]["sd"] > 3 * true_sd  # what the old default did
    # no composite node: nothing to choose, markov; a model without the check: markov, said so
    leaf = learn_phha([Activation("x", 0.0, 1.0 + i, "succeeded", run_id=i) for i in range(4)], "x")
    assert leaf["chain"] == {"default": "markov", "checked": False,
                             "reason": "no node with child modes: both chains are the same"}
    del model["chain"]
    old = simulate(model, 100)
    assert old["chain"] == "markov" and "learn it again" in old["chain_reason"]


# ------------------------------------------------------------------ calibration and its n

def _pred(n: int = 2000) -> dict:
    return simulate(learn_phha(_plan_like(6), "plan"), n, seed=2)


def test_calibration_reports_its_n_and_refuses_ks_below_five() -> None:
    pred = _pred()
    two = calibration(pred, [36.0, 37.0], ["succeeded", "succeeded"])
    assert two["calibration_n"] == 2 and two["calibration_tested"] is False
    assert two["ks_pvalue"] is None and two["ks_statistic"] is None
    assert two["calibration_warning"].startswith("n = 2: too few runs to test calibration")
    five = calibration(pred, [35.0, 36.0, 37.0, 38.0, 39.0], ["succeeded"] * 5)
    assert five["calibration_tested"] is True and five["calibration_warning"] is None
    assert 0.0 <= five["ks_pvalue"] <= 1.0 and five["calibration_n"] == 5
    assert five["sd_ratio"] == pytest.approx(pred["duration"]["sd"] / float(np.std([35, 36, 37, 38, 39], ddof=1)))


# ------------------------------------------------------------------ rejected fits

def _bimodal() -> list[float]:
    rng = np.random.default_rng(0)
    return [float(x) for x in np.r_[rng.normal(10.0, 0.5, 60), rng.normal(50.0, 0.5, 60)]]


def test_a_fit_its_own_ks_rejects_is_marked_and_falls_back_to_the_data() -> None:
    fit = st.fit_duration(_bimodal())
    assert fit["rejected"] is True and fit["use"] == "empirical" and fit["ks_pvalue"] < st.FIT_REJECT_P
    assert all(c["rejected"] for c in fit["candidates"])
    good = st.fit_duration(np.random.default_rng(1).gamma(2.0, 1.5, size=400))
    assert good["rejected"] is False and good["use"] == "fit" and good["family"] == "gamma"
    # never a rejected family over an accepted one
    for seed in range(20):
        f = st.fit_duration(np.random.default_rng(seed).lognormal(1.0, 0.4, size=30))
        assert not f["rejected"] or all(c["rejected"] for c in f["candidates"])
    xs = _bimodal()
    model = learn_phha([Activation("leaf", 0.0, d, "succeeded", run_id=i) for i, d in enumerate(xs)], "leaf")
    assert model["nodes"]["leaf"]["duration"]["fit"]["rejected"] is True
    res = simulate(model, 3000, seed=0, sampler="fitted")
    assert res["fit_fallbacks"] == ["leaf (succeeded)"]
    assert set(res["durations"]) <= {round(x, 6) for x in xs}  # the observed durations, not the bad fit
    assert "REJECTED" in to_mermaid(model) and "REJECTED" in to_dot(model)


# ------------------------------------------------------------------ the agenda

def _obs(run: int, ctx: str, failed: bool, i: int) -> TaskObs:
    return TaskObs(run_id=run, name="navigate", kind="primitive", context=ctx, path=f"{ctx}/navigate",
                   failed=failed, failure_class="navigation-blocked" if failed else None, duration=5.0 + 0.01 * i)


def test_agenda_spec_names_are_unique() -> None:
    obs = [_obs(1, "/set-the-table/go-to", True, i) for i in range(10)]
    obs += [_obs(2, "/clean-floor/go-to", True, i) for i in range(10)]
    obs += [_obs(3, "/tour", False, i) for i in range(20)]
    ag = analyse(obs, min_count=5)
    names = [f.spec_name for f in ag.findings]
    assert len(names) == 3 and len(set(names)) == 3, names
    assert {"navigate-in-set-the-table-go-to", "navigate-in-clean-floor-go-to", "navigate-in-tour"} == set(names)
    for f in ag.findings:
        assert f"name: {f.spec_name}\n" in f.spec_text and f"automaton: {f.spec_name}\n" in f.spec_text


class _Row:
    def __init__(self, id: int, plan: str, seed: int, args: dict | None = None, world: str = "kitchen") -> None:
        self.id, self.plan, self.plan_file, self.world, self.seed, self.args = id, plan, f"{plan}.yaml", world, seed, args


def test_identical_runs_are_one_sample() -> None:
    rows = [_Row(1, "p", 0), _Row(2, "p", 0), _Row(3, "p", 1), _Row(4, "p", 0, {}), _Row(5, "p", 0, {"n": 2}),
            _Row(6, "p", 0, world="kitchen_small"), _Row(7, "q", 0)]
    kept, copies = agenda_mod.distinct_runs(rows)
    assert [r.id for r in kept] == [1, 3, 5, 6, 7] and copies == {1: [2, 4]}  # no args == {} args


@pytest.fixture(scope="module")
def copies_stores(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str]:
    """The same runs twice: once with the seed-0 set-the-table run stored 4 times."""
    from roll_cli.stages.run import collect

    base = tmp_path_factory.mktemp("copies")
    one, four = str(base / "one.db"), str(base / "four.db")
    for db, copies in ((one, 1), (four, 4)):
        for _ in range(copies):
            collect([], ROOT / "plans" / "set_table.yaml", db, runs=1, seed=0)
        collect([], ROOT / "plans" / "set_table.yaml", db, runs=1, seed=1)
        collect([], ROOT / "plans" / "clean_floor.yaml", db, runs=2, seed=0)
    return one, four


def test_agenda_counts_four_copies_of_a_run_once(copies_stores: tuple[str, str]) -> None:
    from roll_cli.stages.agenda import agenda

    one, four = copies_stores
    a1, a4 = agenda(one, min_count=3), agenda(four, min_count=3)
    assert a4.runs == a1.runs == 4 and a4.tasks == a1.tasks
    assert a4.identical_runs == {1: [2, 3, 4]} and a1.identical_runs == {}
    assert a4.tested == a1.tested
    assert [(f.task, f.context, f.strength) for f in a4.findings] == [(f.task, f.context, f.strength)
                                                                      for f in a1.findings]
    res = runner.invoke(app, ["agenda", "--store", four, "--min-count", "3", "--json"])
    assert res.exit_code == 0, res.output
    js = json.loads(res.output)
    assert js["identical_runs"] == [{"kept": 1, "copies": [2, 3, 4]}] and js["runs_not_counted"] == 3


# ------------------------------------------------------------------ the kitchen, end to end

def test_set_the_table_default_chain_and_a_two_run_compare(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's case: 6 set-the-table runs (about 111 s each); the default simulation
    must not predict sd ~110 s and a 5 % quantile of ~12 s, and a compare over 2 runs
    must not print a KS p-value as if it tested anything."""
    from roll_cli.stages.run import collect

    store = str(tmp_path / "episodes.db")
    collect([ROOT / "specs" / "set_table_episode.yaml"], ROOT / "plans" / "set_table.yaml", store, runs=6, seed=0)
    model_file = tmp_path / "set_table.json"
    res = runner.invoke(app, ["model", "--automaton", "set-table", "--store", store, "--out", str(model_file), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["chain"]["default"] == "sequences"
    sim = json.loads(runner.invoke(app, ["model", "simulate", str(model_file), "--runs", "5000", "--json"]).output)
    assert sim["chain"] == "sequences" and sim["duration"]["sd"] < 25.0 and sim["duration"]["quantiles"]["0.05"] > 80.0
    monkeypatch.chdir(ROOT)
    res = runner.invoke(app, ["model", "simulate", str(model_file), "--runs", "2", "--seed", "100", "--compare",
                              str(ROOT / "plans" / "set_table.yaml"), "--store", str(tmp_path / "cmp.db")])
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "calibration NOT tested: n = 2" in text and "KS p =" not in text and "chain sequences" in text


def test_crps_is_the_brute_force_score() -> None:
    from roll_cli.behaviour.simulate import crps

    x = np.random.default_rng(0).normal(size=400)
    ys = [-1.0, 0.0, 0.3, 2.5, float(x[3]), 9.0]
    brute = [np.mean(np.abs(x - y)) - 0.5 * np.mean(np.abs(x[:, None] - x[None, :])) for y in ys]
    assert crps(x, ys) == pytest.approx(brute, abs=1e-9)
    assert crps([5.0, 5.0], [5.0]) == [0.0] and crps([5.0], [7.0]) == [2.0]


def test_a_bad_chain_block_is_a_spec_error(tmp_path: Path) -> None:
    from roll_cli.core.errors import SpecError
    from roll_cli.stages.model import load_model

    model = learn_phha(_plan_like(3), "plan")
    f = tmp_path / "m.json"
    for bad in ({"default": "second-order"}, "sequences"):
        f.write_text(json.dumps({**model, "chain": bad}))
        with pytest.raises(SpecError, match="`chain` must be"):
            load_model(f)
    f.write_text(json.dumps(model))
    assert load_model(f)["chain"]["default"] == "sequences"
