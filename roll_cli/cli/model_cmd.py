"""``roll model``: learn a PHHA from experiences (default), ``roll model simulate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import typer

from roll_cli.cli.common import (
    ForceOpt,
    JsonOpt,
    LockTimeoutOpt,
    RollGroup,
    StoreOpt,
    lock_timeout,
    print_json,
    store_url,
    user_errors,
)

model_app = typer.Typer(
    help="Probabilistic hierarchical hybrid automata (PHHA): learn one from stored experiences "
    "(`roll model --automaton NAME`), then sample it (`roll model simulate FILE`).",
    invoke_without_command=True,
    no_args_is_help=False,
    cls=RollGroup,
)



def _node_table(model: dict[str, Any]) -> Any:
    from rich.table import Table


    t = Table(title=f"PHHA of {model['automaton']} ({model['activations']} activations, {model['runs']} runs)")
    for c in ("node", "n", "fail", "outcomes", "mean s", "sd", "median", "p95", "fit (KS p)"):
        t.add_column(c, justify="left" if c in ("node", "outcomes", "fit (KS p)") else "right")
    for path, nd in model["nodes"].items():
        d = nd["duration"]
        outs = ", ".join(f"{k} {v['p']:.2f}" for k, v in list(nd["outcomes"].items())[:3])
        q = d.get("quantiles", {})
        t.add_row(path, str(nd["n"]), f"{nd['failure_rate']:.2f}", outs,
                  *(f"{v:.2f}" if isinstance(v, float) else "-" for v in (d.get("mean"), d.get("sd"), q.get("0.5"),
                                                                         q.get("0.95"))),
                  _fit_cell(d.get("fit")))
    return t


def _fit_cell(fit: dict[str, Any] | None) -> str:
    """The family and KS p of a duration fit; ``rejected`` when its own KS test rejects it."""
    if not fit:
        return "-"
    return f"{fit['family']} ({fit['ks_pvalue']:.2f})" + (" rejected" if fit.get("rejected") else "")


def _transition_table(model: dict[str, Any]) -> Any:
    from rich.table import Table

    t = Table(title="transitions")
    for c in ("node", "from", "to", "p", "n"):
        t.add_column(c, justify="right" if c in ("p", "n") else "left")
    for path, nd in model["nodes"].items():
        for src, dsts in (nd.get("transitions") or {}).items():
            for dst, v in dsts.items():
                t.add_row(path, src, dst, f"{v['p']:.3f}", str(v["n"]))
    return t


@model_app.callback()
@user_errors
def model(
    ctx: typer.Context,
    automaton: Annotated[str | None, typer.Option("--automaton", help="Root automaton path, e.g. place or navigation.")] = None,
    plan: Annotated[str | None, typer.Option("--plan", help="Only experiences of runs of this plan (name or plan file).")] = None,
    spec: Annotated[Path | None, typer.Option("--spec", help="Behaviour model spec (behaviour-model: conditions).")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write the model JSON here (and .mmd, and .png when dot exists).")] = None,
    force: ForceOpt = False,
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Learn a PHHA from stored experiences: transition, outcome and duration distributions."""
    if ctx.invoked_subcommand is not None:
        return
    from roll_cli.cli.render import console
    from roll_cli.stages.model import learn_model

    result = learn_model(automaton, store_url(store), plan=plan, model_spec=spec, out=out, force=force,
                         lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(result.to_json())
        return
    console.print(_node_table(result.model))
    rejected = [p for p, nd in result.model["nodes"].items() if (nd["duration"].get("fit") or {}).get("rejected")]
    if rejected:
        console.print("fits rejected by their own KS test (the fitted sampler draws the observed durations): "
                      + ", ".join(rejected), markup=False, soft_wrap=True)
    rec = result.model.get("chain") or {}
    if rec:
        console.print(f"default chain {rec['default']}: {rec['reason']}", markup=False, soft_wrap=True)
    if any(nd.get("transitions") for nd in result.model["nodes"].values()):
        console.print(_transition_table(result.model))
    for cond in result.model["conditions"]:
        from rich.table import Table

        t = Table(title=f"{cond['node']} given {cond['given']}")
        for c in ("bin", "n", "success", "fail", "mean s"):
            t.add_column(c)
        for row in cond["rows"]:
            d = row["duration"]
            t.add_row(row["bin"], str(row["n"]), f"{row['success_rate']:.2f}", f"{row['failure_rate']:.2f}",
                      f"{d['mean']:.2f}" if d.get("n") else "-")
        console.print(t)
    typer.echo(result.mermaid)
    if result.out:
        console.print(f"wrote {result.out} and {result.out.with_suffix('.mmd')}"
                      + (f" and {result.png}" if result.png else ""), markup=False)
    for n in result.notes:
        console.print(f"[yellow]note:[/] {n}")


@model_app.command("simulate")
@user_errors
def simulate(
    file: Annotated[Path, typer.Argument(help="Model JSON written by `roll model --out`.")],
    runs: Annotated[int, typer.Option("--runs", min=1, help="Simulated activations (and real runs with --compare).")] = 1000,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the sampler (and of the first real run).")] = 0,
    sampler: Annotated[Literal["empirical", "fitted"], typer.Option(
        "--sampler", help="empirical (bootstrap) or fitted (parametric).")] = "empirical",
    chain: Annotated[Literal["auto", "markov", "sequences"], typer.Option(
        "--chain", help="auto (the model's held-out choice), markov (first-order transitions) "
        "or sequences (observed mode sequences).")] = "auto",
    compare: Annotated[Path | None, typer.Option("--compare", help="Run this plan file --runs times and compare.")] = None,
    plan_name: Annotated[str | None, typer.Option("--plan-name", help="Plan in the --compare file.")] = None,
    args: Annotated[str | None, typer.Option("--args", help="Plan arguments for --compare, e.g. '{n: 10}'.")] = None,
    world: Annotated[str | None, typer.Option("--world", help="World layout for --compare.")] = None,
    spec: Annotated[Path | None, typer.Option("--spec", help="Experience spec for --compare (default: found by hash in specs/).")] = None,
    sim_runs: Annotated[int, typer.Option("--simulations", min=1, help="Simulated activations for --compare.")] = 10000,
    store: StoreOpt = None,
    lock_wait: LockTimeoutOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Monte Carlo sampling of a PHHA: predicted duration and failure rate (and calibration with --compare)."""
    from roll_cli.cli.render import console, kv_table

    if compare is None:
        from roll_cli.stages.model import simulate_model

        res = simulate_model(file, runs, seed=seed, sampler=sampler, chain=chain)
        res.pop("durations", None)
        if json_out:
            print_json(res)
            return
        d = res["duration"]
        console.print(kv_table(f"simulated {res['runs']} activations of {res['node']}", [
            ("mean duration (s)", f"{d['mean']:.3f}"), ("sd (s)", f"{d['sd']:.3f}"),
            *((f"quantile {q}", f"{v:.3f}") for q, v in d["quantiles"].items()),
            ("failure rate", f"{res['failure_rate']:.3f}"),
            ("outcomes", ", ".join(f"{k} {v:.3f}" for k, v in res["outcomes"].items()))]))
        _chain_notes(res)
        return
    from roll_cli.stages.model import compare as stage
    from roll_cli.stages.session import parse_args_yaml

    res = stage(file, compare, runs, store_url(store), seed=seed, sim_runs=sim_runs, sampler=sampler, chain=chain,
                world_file=world, spec_file=spec, plan_name=plan_name, args=parse_args_yaml(args),
                lock_timeout=lock_timeout(lock_wait))
    if json_out:
        print_json(res)
        return
    p, o = res["predicted"], res["observed"]
    rows = [("mean (s)", p["mean"], o["mean"]), ("sd (s)", p["sd"], o["sd"]),
            *((f"quantile {q}", p["quantiles"][q], o["quantiles"][q]) for q in p["quantiles"]),
            ("failure rate", p["failure_rate"], o["failure_rate"]), ("n", p["n"], o["n"])]
    from rich.table import Table

    t = Table(title=f"calibration of {res['automaton']} on {res['plan']} ({len(res['runs'])} runs)")
    for c in ("", "predicted", "observed"):
        t.add_column(c)
    for name, a, b in rows:
        t.add_row(name, f"{a:.3f}" if isinstance(a, float) else str(a), f"{b:.3f}" if isinstance(b, float) else str(b))
    console.print(t)
    n = res["calibration_n"]
    if res["calibration_tested"]:
        console.print(f"relative error of the mean {res['mean_relative_error']:+.1%}; 90 % interval coverage "
                      f"{res['coverage_90']:.2f} (n = {n}); KS p = {res['ks_pvalue']:.3f} (n = {n})", markup=False)
    else:
        console.print(f"relative error of the mean {res['mean_relative_error']:+.1%}; calibration NOT tested: "
                      f"{res['calibration_warning']}", markup=False)
    _chain_notes(res)


def _chain_notes(res: dict[str, Any]) -> None:
    """The chain simulated and why, and the fits the fitted sampler did not trust."""
    from roll_cli.cli.render import console

    console.print(f"chain {res['chain']}: {res['chain_reason']}", markup=False, soft_wrap=True)
    if res.get("fit_fallbacks"):
        console.print("fits rejected by their own KS test, sampled from the observed durations: "
                      + ", ".join(res["fit_fallbacks"]), markup=False, soft_wrap=True)
