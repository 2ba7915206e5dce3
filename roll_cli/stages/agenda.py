"""``roll agenda``: scan the task trees of stored runs for tasks that fail more often
or take longer in one context, and generate experience specs for those contexts.

The stage reads runs and task trees from the store and hands them to
:mod:`roll_cli.behaviour.agenda`; every generated spec is checked by the experience
spec loader before it is reported or written. See docs/behaviour.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from roll_cli.core.errors import StoreError


def agenda(store_url: str, *, min_count: int = 5, alpha: float = 0.05, correction: str = "bh",
           out: str | Path | None = None, plan: str | None = None, force: bool = False,
           lock_timeout: float | None = None) -> Any:
    """Build the learning agenda of the store's runs.

    Args:
        store_url: The experience store.
        min_count: Fewest tasks in a context (and elsewhere) for it to be tested.
        alpha: Adjusted p-value at or below which a group is a finding.
        correction: ``bh`` or ``holm``.
        out: Directory to write one spec file per finding (``NN-name.yaml``).
        plan: Only runs of this plan (name).
        force: Replace existing spec files in ``out``.

    Runs identical in plan, plan file, world, seed and arguments are copies of one run
    (the simulation is deterministic): only the first of each is observed, the others
    are listed in ``identical_runs``.

    Returns:
        The :class:`~roll_cli.behaviour.agenda.Agenda`; ``written`` lists the files.

    Raises:
        StoreError: no store, or no finished runs in it.
    """
    from roll_cli.automata import load_experience_text
    from roll_cli.behaviour import analyse, observations
    from roll_cli.behaviour.agenda import distinct_runs
    from roll_cli.store import open_store

    if min_count < 1:
        from roll_cli.core.errors import SpecError

        raise SpecError("--min-count must be at least 1")
    with open_store(store_url, readonly=True, lock_timeout=lock_timeout) as store:
        # a run whose task tree was dropped (`store prune --drop-task-trees`) has no tasks to observe
        runs = [r for r in store.runs() if r.complete and r.tasks_dropped is None and (plan is None or r.plan == plan)]
        if not runs:
            what = f" of plan {plan!r}" if plan else ""
            raise StoreError(f"store {store.url} holds no finished runs{what} to build an agenda from "
                             "(run `roll run` or `roll collect` first)")
        runs, copies = distinct_runs(runs)  # identical runs are one sample, not several
        obs = observations((r.id, store.tasks(r.id)) for r in runs)
    result = analyse(obs, min_count=min_count, alpha=alpha, correction=correction)
    result.identical_runs = copies
    for f in result.findings:
        load_experience_text(f.spec_text, file=f"<agenda finding {f.rank}>")
    written: list[str] = []
    if out is not None:
        from roll_cli.core.outputs import OutputError, check_outputs, write_text
        from roll_cli.stages.session import output_policy

        d = Path(out)
        if d.exists() and not d.is_dir():
            raise OutputError(f"--out {d} is not a directory (agenda writes one spec file per finding into it)")
        policy = output_policy(force, store_url)
        files = check_outputs([d / f"{f.rank:02d}-{f.spec_name}.yaml" for f in result.findings], policy,
                              what="spec file")
        for f, p in zip(result.findings, files, strict=True):
            write_text(p, f.spec_text, policy, what="spec file", checked=True)
            written.append(str(p))
    result.written = written
    return result
