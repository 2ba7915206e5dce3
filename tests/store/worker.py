"""A separate process that writes runs into a store (for the concurrency and crash tests).

``python -m tests.store.worker URL NAME RUNS PLACES GRIPS [GO_FILE]``: waits for GO_FILE
(if given), then writes RUNS runs of PLACES x GRIPS activations, tagged ``NAME r<i>``.
Prints ``begin <id>``, ``finishing <id>`` and ``committed <id> <n> <seconds>`` lines, flushed.
"""

from __future__ import annotations

import os
import sys
import time
from datetime import UTC, datetime

from roll_cli.store import open_store
from tests.store import factory

SPEC_HASH = "c" * 64


def main(argv: list[str]) -> int:
    url, name, runs, places, grips = argv[0], argv[1], int(argv[2]), int(argv[3]), int(argv[4])
    go = argv[5] if len(argv) > 5 else None
    if go:
        deadline = time.monotonic() + 60
        while not os.path.exists(go) and time.monotonic() < deadline:
            time.sleep(0.005)
    store = open_store(url)
    sid = store.register_spec("experience", "kitchen", SPEC_HASH, factory.SPEC_TEXT)
    for i in range(runs):
        run_id = store.begin_run(factory.info(plan=name, seed=i), datetime.now(UTC))
        print(f"begin {run_id}", flush=True)
        exps = factory.tree(SPEC_HASH, n_places=places, grips_per_place=grips, tag=f"{name}r{i}")
        print(f"finishing {run_id}", flush=True)
        t0 = time.perf_counter()
        store.finish_run(run_id, factory.summary(), exps, {SPEC_HASH: sid}, datetime.now(UTC))
        print(f"committed {run_id} {len(exps)} {time.perf_counter() - t0:.4f}", flush=True)
    store.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
