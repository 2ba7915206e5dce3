"""PHHA learning and Monte Carlo sampling on synthetic stores with known laws (real
SQLite files, written through the store's API)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roll_cli.behaviour import END, START, check_model, learn_phha, simulate, to_dot, to_mermaid
from roll_cli.core.errors import LearningError, SpecError, StoreError
from roll_cli.stages.model import learn_model, load_model, simulate_model
from roll_cli.store import open_store
from tests.behaviour.factories import CHAIN, DURATION, Truth, synthetic_places, write_run

#: Transition probabilities are recovered within this absolute tolerance from 1500
#: parent activations (about 3 binomial standard deviations for p = 0.5 and the
#: smallest state count, ~300 visits of `release`).
P_TOL = 0.08


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Truth]:
    db = tmp_path_factory.mktemp("phha") / "roll.db"
    truth = Truth()
    with open_store(str(db)) as st:
        for seed in range(3):
            write_run(st, synthetic_places(500, seed, truth), seed=seed, plan="synthetic" if seed < 2 else "other")
    return str(db), truth


def test_transition_probabilities_recovered(synthetic: tuple[str, Truth]) -> None:
    url, truth = synthetic
    model = learn_model("place", url).model
    assert model["activations"] == 1500 and model["runs"] == 3
    trans = model["nodes"]["place"]["transitions"]
    assert set(trans) == {START, "place/grip", "place/release"}
    for src, succ in CHAIN.items():
        key = src if src == START else f"place/{src}"
        got = trans[key]
        counted = truth.transitions[src]
        total = sum(counted.values())
        for dst, p in succ.items():
            dkey = dst if dst == END else f"place/{dst}"
            assert abs(got[dkey]["p"] - p) <= P_TOL, (src, dst, got[dkey]["p"], p)
            # and exactly the empirical frequency of what was generated
            assert got[dkey]["n"] == counted[dst]
            assert got[dkey]["p"] == pytest.approx(counted[dst] / total, abs=1e-12)
        assert sum(v["p"] for v in got.values()) == pytest.approx(1.0)
    assert model["nodes"]["place"]["children"] == ["place/grip", "place/release"]
    assert "transitions" not in model["nodes"]["place/grip"]  # a leaf mode


def test_outcome_and_duration_distributions(synthetic: tuple[str, Truth]) -> None:
    url, truth = synthetic
    model = learn_model("place", url).model
    for node, key in (("place", "place"), ("grip", "place/grip"), ("release", "place/release")):
        got = {k: v["n"] for k, v in model["nodes"][key]["outcomes"].items()}
        assert got == truth.outcomes[node]
    place = model["nodes"]["place"]["duration"]
    want = np.asarray(truth.place_durations)
    assert place["n"] == want.size
    assert place["mean"] == pytest.approx(want.mean(), rel=1e-9)
    assert place["sd"] == pytest.approx(want.std(ddof=1), rel=1e-9)
    for q in ("0.05", "0.5", "0.95"):
        assert place["quantiles"][q] == pytest.approx(np.quantile(want, float(q)), rel=1e-6)
    # grips are lognormal(s=0.25, scale=3): the fit finds the family and its parameters
    s, scale = DURATION["grip"]
    fit = model["nodes"]["place/grip"]["duration"]["fit"]
    assert fit["family"] == "lognormal"
    assert fit["params"]["s"] == pytest.approx(s, rel=0.08)
    assert fit["params"]["scale"] == pytest.approx(scale, rel=0.03)
    assert fit["ks_pvalue"] > 0.01
    assert {c["family"] for c in fit["candidates"]} == {"lognormal", "gamma", "weibull", "normal"}
    by = model["nodes"]["place/grip"]["duration_by_outcome"]
    assert set(by) == {"succeeded", "failed:grip-out-of-reach"}


def test_plan_filter_and_conditional_table(synthetic: tuple[str, Truth], tmp_path: Path) -> None:
    url, _truth = synthetic
    assert learn_model("place", url, plan="synthetic").model["activations"] == 1000
    assert learn_model("place", url, plan="other").model["activations"] == 500
    with pytest.raises(LearningError, match="plan 'nope'"):
        learn_model("place", url, plan="nope")
    spec = tmp_path / "grip_given_distance.yaml"
    spec.write_text("""behaviour-model:
  automaton: place
  conditions:
    - node: place/grip
      given: "distance(begin('robot'), begin('object'))"
      bins: [0, 0.5, 0.7, 1.0]
""", encoding="utf-8")
    model = learn_model(None, url, model_spec=spec).model
    (cond,) = model["conditions"]
    rows = {r["bin"]: r for r in cond["rows"]}
    assert list(rows) == ["[0, 0.5)", "[0.5, 0.7)", "[0.7, 1]"]
    assert sum(r["n"] for r in rows.values()) == model["nodes"]["place/grip"]["n"]
    assert rows["[0.7, 1]"]["failure_rate"] == 1.0  # far grips always fail
    assert rows["[0, 0.5)"]["failure_rate"] == pytest.approx(0.2, abs=0.06)
    assert rows["[0.5, 0.7)"]["failure_rate"] == pytest.approx(0.2, abs=0.06)
    assert cond["evaluation_errors"] == 0


def test_model_spec_errors(tmp_path: Path, synthetic: tuple[str, Truth]) -> None:
    url, _ = synthetic
    bad = tmp_path / "bad.yaml"
    bad.write_text("behaviour-model:\n  conditions:\n    - node: place/grip\n      given: \"eval('1')\"\n")
    with pytest.raises(SpecError, match="unknown function 'eval'"):
        learn_model("place", url, model_spec=bad)
    bad.write_text("behaviour-model:\n  conditions:\n    - node: place/grip\n      given: duration\n      bins: [1, 0]\n")
    with pytest.raises(SpecError, match="strictly increasing"):
        learn_model("place", url, model_spec=bad)
    bad.write_text("behaviour-model:\n  conditions:\n    - {node: place/grip, given: robot}\n")
    with pytest.raises(SpecError, match="unknown name 'robot'"):
        learn_model("place", url, model_spec=bad)
    bad.write_text("behaviour-model:\n  conditions:\n    - {node: place/hold, given: duration}\n")
    with pytest.raises(SpecError, match="no such node"):
        learn_model("place", url, model_spec=bad)
    bad.write_text("behaviour-model:\n  colours: 3\n")
    with pytest.raises(SpecError, match=r"bad.yaml:1: schema violation.*colours"):
        learn_model("place", url, model_spec=bad)


def test_unknown_automaton_and_empty_store(synthetic: tuple[str, Truth], tmp_path: Path) -> None:
    url, _ = synthetic
    with pytest.raises(LearningError, match=r"no experiences of automaton 'pick'.*known: place"):
        learn_model("pick", url)
    empty = tmp_path / "empty.db"
    open_store(str(empty)).close()
    with pytest.raises(StoreError, match="holds no experiences"):
        learn_model("place", str(empty))
    with pytest.raises(StoreError, match="no store here"):
        learn_model("place", str(tmp_path / "missing.db"))


def _hand_model() -> dict:
    """A PHHA with a known law: `a` is visited a geometric number of times (mean 2),
    lasts 2 s each, fails with p 0.1; the root adds 1 s and fails iff a child failed."""
    leaf = {"path": "r/a", "parent": "r", "children": [], "n": 10,
            "outcomes": {"succeeded": {"n": 9, "p": 0.9}, "failed:x": {"n": 1, "p": 0.1}},
            "failure_rate": 0.1,
            "duration": {"n": 10, "mean": 2.0, "samples": [2.0] * 10},
            "duration_by_outcome": {"succeeded": {"n": 9, "samples": [2.0] * 9},
                                    "failed:x": {"n": 1, "samples": [2.0]}}}
    root = {"path": "r", "parent": None, "children": ["r/a"], "n": 10,
            "outcomes": {"succeeded": {"n": 8, "p": 0.8}, "failed:x": {"n": 2, "p": 0.2}}, "failure_rate": 0.2,
            "duration": {"n": 10, "mean": 5.0, "samples": [5.0] * 10},
            "duration_by_outcome": {},
            "transitions": {START: {"r/a": {"n": 10, "p": 1.0}},
                            "r/a": {"r/a": {"n": 10, "p": 0.5}, END: {"n": 10, "p": 0.5}}},
            "residual": {"n": 10, "mean": 1.0, "samples": [1.0] * 10},
            "outcome_given_child": {"child-failed": {"failed:x": {"n": 2, "p": 1.0}},
                                    "no-child-failed": {"succeeded": {"n": 8, "p": 1.0}}}}
    return {"format": "roll-phha/1", "automaton": "r", "nodes": {"r": root, "r/a": leaf}, "conditions": []}


def test_monte_carlo_of_a_known_phha() -> None:
    m = check_model(_hand_model())
    res = simulate(m, 40_000, seed=3)
    # E[total] = 1 + 2 * E[visits] = 5; sd = 2 * sqrt(2), so the standard error is 0.014
    assert res["duration"]["mean"] == pytest.approx(5.0, abs=0.06)
    assert res["duration"]["min"] == 3.0
    # P(no child failed) = E[0.9^V], V ~ geometric(0.5) on 1, 2, ...: 0.45 / 0.55
    assert res["failure_rate"] == pytest.approx(1 - 0.45 / 0.55, abs=0.012)
    assert simulate(m, 100, seed=3)["durations"] == simulate(m, 100, seed=3)["durations"]  # seeded


def test_sequences_chain_replays_observed_mode_sequences() -> None:
    """chain="sequences": whole observed sequences, weighted; here one of 3 visits of `a`
    (p 0.25) or one visit (p 0.75): E[total] = 1 + 2 * (0.25 * 3 + 0.75) = 4, and the
    total takes only the two values 7 and 3 (the geometric chain gives 3, 5, 7, 9, ...)."""
    m = _hand_model()
    m["nodes"]["r"]["sequences"] = [{"modes": ["r/a"], "n": 30, "p": 0.75},
                                    {"modes": ["r/a", "r/a", "r/a"], "n": 10, "p": 0.25}]
    m = check_model(m)
    res = simulate(m, 40_000, seed=3, chain="sequences")
    assert res["chain"] == "sequences" and set(res["durations"]) == {3.0, 7.0}
    assert res["duration"]["mean"] == pytest.approx(4.0, abs=0.05)
    assert len(set(simulate(m, 2_000, seed=3)["durations"])) > 2   # the Markov chain is still the default
    with pytest.raises(SpecError, match="unknown chain"):
        simulate(m, 10, chain="second-order")
    with pytest.raises(SpecError, match="keeps no observed sequences for r"):  # never a silent Markov fallback
        simulate(check_model(_hand_model()), 10, chain="sequences")
    m["nodes"]["r"]["sequences"][0]["modes"] = ["r/nope"]
    with pytest.raises(SpecError, match="unknown mode 'r/nope'"):
        check_model(m)


def test_simulation_of_the_learnt_model_matches_the_data(synthetic: tuple[str, Truth], tmp_path: Path) -> None:
    url, truth = synthetic
    out = tmp_path / "place.json"
    res = learn_model("place", url, out=out)
    assert out.exists() and out.with_suffix(".mmd").read_text() == res.mermaid
    m = load_model(out)
    want = np.asarray(truth.place_durations)
    for sampler in ("empirical", "fitted"):
        sim = simulate_model(out, 20_000, seed=1, sampler=sampler)
        # composed from child modes: mean within 3 %, failure rate within 0.02
        assert sim["duration"]["mean"] == pytest.approx(want.mean(), rel=0.03), sampler
        assert sim["failure_rate"] == pytest.approx(m["nodes"]["place"]["failure_rate"], abs=0.02), sampler
    seq = simulate_model(out, 20_000, seed=1, chain="sequences")  # the observed mode sequences, replayed
    assert sum(q["n"] for q in m["nodes"]["place"]["sequences"]) == m["nodes"]["place"]["n"]
    assert seq["duration"]["mean"] == pytest.approx(want.mean(), rel=0.03)
    assert "[*] --> n_place_grip" in res.mermaid and "n_place_grip --> n_place_release : 0.6" in res.mermaid
    assert "digraph phha" in to_dot(m) and to_mermaid(m) == res.mermaid


def test_bad_model_files(tmp_path: Path) -> None:
    f = tmp_path / "m.json"
    with pytest.raises(SpecError, match="no such model file"):
        load_model(f)
    f.write_text("{not json")
    with pytest.raises(SpecError, match="not a JSON model"):
        load_model(f)
    f.write_text(json.dumps({"format": "other"}))
    with pytest.raises(SpecError, match="not a behaviour model"):
        load_model(f)
    bad = _hand_model()
    bad["nodes"]["r"]["transitions"][START]["r/a"]["p"] = 0.7
    f.write_text(json.dumps(bad))
    with pytest.raises(SpecError, match="transitions from .START.: probabilities sum to 0.7"):
        load_model(f)
    with pytest.raises(LearningError, match="no experiences"):
        learn_phha([], "x")
    with pytest.raises(SpecError, match="unknown sampler"):
        simulate(_hand_model(), 10, sampler="magic")


def test_malformed_model_nodes_are_spec_errors(tmp_path: Path) -> None:
    f = tmp_path / "m.json"
    bad = _hand_model()
    bad["nodes"]["r/a"]["outcomes"] = {"succeeded": {"n": 1}}
    f.write_text(json.dumps(bad))
    with pytest.raises(SpecError, match="malformed behaviour model"):
        load_model(f)
    bad = _hand_model()
    bad["nodes"]["r"]["transitions"]["r/a"]["r/b"] = bad["nodes"]["r"]["transitions"]["r/a"].pop(END)
    f.write_text(json.dumps(bad))
    with pytest.raises(SpecError, match="unknown mode 'r/b'"):
        load_model(f)
