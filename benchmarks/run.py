"""``make bench``: every figure, each measured side by side in one run, printed as ratios.

Figures (BENCHMARKS.md holds the latest with this command): CLI start; simulation
real-time factor and overhead against bare stepping; collection overhead; dispatch cost
per event; store bulk writes and retrieval on SQLite and PostgreSQL; storage against
logging everything; the peak memory of exporting and showing 1,000,000 values; the
costs that should stay flat as a store grows, at 1x, 3x and 9x a base size (``--quick``:
a smaller base); ``roll report`` of 100 runs and 10,000 activations, as a fresh process
(floor: 10 s; exit 1 when it is over); the Figure 7 protocol's wall time.
"""

from __future__ import annotations

import sys


def main() -> None:
    """Run every benchmark in turn."""
    from benchmarks import (
        campaign_bench,
        dispatch_bench,
        export_bench,
        interpreter_bench,
        pipeline_bench,
        report_bench,
        scaling_bench,
        sim_bench,
        store_bench,
    )

    quick = "--quick" in sys.argv
    print("# roll benchmarks (medians over repetitions, min and max; ratios measured side by side)\n")
    print("## Simulation", flush=True)
    sim_bench.main([])
    print("\n## Dispatch", flush=True)
    dispatch_bench.main()
    print("\n## Interpreter", flush=True)
    interpreter_bench.main()
    print("\n## Store", flush=True)
    store_bench.main()
    print("\n## Bounded output", flush=True)
    export_bench.main()
    print("\n## Scaling (1x, 3x, 9x a store)", flush=True)
    scaling_bench.main(["--quick"] if quick else [])
    print("\n## Campaigns (executors, PostgreSQL ingest; docs/scale.md)", flush=True)
    campaign_bench.main(["--quick"] if quick else [])
    print("\n## Report (roll report of 100 runs, 10,000 activations)", flush=True)
    report = report_bench.main(["--quick"] if quick else [])
    print(flush=True)
    pipeline_bench.main(figure7=not quick)
    if not report.ok:  # a missed floor is a failure, not a line to overlook
        print(f"\nroll report: median {report.median:.2f} s is OVER the floor of {report_bench.FLOOR:.0f} s",
              flush=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
