"""Bounded output: the peak memory of exporting and showing 1,000,000 data values.

``python -m benchmarks.export_bench`` (or ``make bench``) builds two SQLite stores of
1,000,000 data values each — 20,000 activations of 50 values, and one activation of
1,000,000 interval samples — and measures, each in a fresh process (``wait4``'s
``ru_maxrss``), side by side:

* the baseline: a process that imports roll's store and opens the store;
* ``roll store export`` as CSV (streamed; the floor is a peak under 150 MB);
* the whole table read at once (``ExperienceStore.flatten``), as the export did before;
* ``roll store show exp:1`` of the one big activation (bounded by ``--limit``).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary

HASH = "e" * 64
FLOOR_MB = 150.0


def build(db: Path, n_runs: int, n_exp: int, n_vals: int, interval: bool = False) -> int:
    """A store of ``n_runs`` x ``n_exp`` activations with ``n_vals`` values each."""
    from roll_cli.store import open_store

    with open_store(str(db)) as store:
        sid = store.register_spec("experience", "big", HASH, "automata: []")
        for r in range(n_runs):
            info = RunInfo("p", None, "toy", r)
            run_id = store.begin_run(info, datetime.now(UTC))
            exps = [Experience(key=k + 1, automaton="big", spec_hash=HASH, parent_key=None, occurrence=k,
                               task_id=None, t_begin=float(k), t_end=k + 1.0, outcome=TaskStatus.SUCCEEDED,
                               data=tuple(Datum("x", DataEvent.INTERVAL, j * 0.01, j * 0.5, seq=j) if interval
                                          else Datum(f"v{j}", DataEvent.END, float(k), k * 0.5 + j)
                                          for j in range(n_vals)))
                    for k in range(n_exp)]
            store.finish_run(run_id, RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=1.0, ticks=1,
                                                tasks=()), exps, {HASH: sid}, datetime.now(UTC))
        return int(store.stats().data_values)


#: Runs a module or code in-process and reports the process's own high-water mark of
#: resident memory (``VmHWM``: per address space, so it starts afresh at ``exec``, unlike
#: ``ru_maxrss``, which a forked child inherits from its parent).
_WRAP = """
import atexit, runpy, sys
def _hwm():
    for line in open('/proc/self/status'):
        if line.startswith('VmHWM:'):
            sys.stderr.write('VmHWM ' + line.split()[1] + '\\n')
atexit.register(_hwm)
kind, what = sys.argv[1], sys.argv[2]
sys.argv = ['roll', *sys.argv[3:]]
runpy.run_module(what, run_name='__main__') if kind == 'module' else exec(what)
"""


def peak(kind: str, what: str, *args: str) -> tuple[float, float]:
    """(peak RSS in MB, wall seconds) of a fresh process running ``python -m what args``
    (``kind`` "module") or the code ``what`` (``kind`` "code")."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _WRAP, kind, what, *args], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True, check=False)
    wall = time.perf_counter() - t0
    kb = [int(ln.split()[1]) for ln in proc.stderr.splitlines() if ln.startswith("VmHWM ")]
    if proc.returncode != 0 or not kb:
        raise RuntimeError(f"{what} {' '.join(args)} failed: {proc.stderr[-500:]}")
    return kb[-1] / 1024.0, wall


def main() -> dict[str, float]:
    """Measure and print; returns the figures."""
    with tempfile.TemporaryDirectory() as tmp:
        wide, deep = Path(tmp) / "wide.db", Path(tmp) / "deep.db"
        n_wide = build(wide, 20, 1000, 50)
        n_deep = build(deep, 1, 1, 1_000_000, interval=True)
        app = "roll_cli.cli.app"
        runs = {
            "baseline": ("code", f"from roll_cli.store import open_store; open_store({str(wide)!r}, create=False)"),
            "export": ("module", app, "store", "export", "-a", "big", "--store", str(wide), "--out",
                       str(Path(tmp) / "w.csv")),
            "export_deep": ("module", app, "store", "export", "-a", "big", "--store", str(deep), "--out",
                            str(Path(tmp) / "d.csv")),
            "flatten_at_once": ("code", "from roll_cli.store import open_store\n"
                                f"s = open_store({str(wide)!r}, create=False)\ncols, rows = s.flatten('big')"),
            "show": ("module", app, "store", "show", "exp:1", "--store", str(deep)),
        }
        fig: dict[str, float] = {}
        for name, argv in runs.items():
            fig[name], fig[f"{name}_s"] = peak(*argv)
    print(f"export {n_wide:,} values (20,000 activations x 50) as CSV: peak RSS {fig['export']:.0f} MB "
          f"({fig['export_s']:.1f} s); baseline process {fig['baseline']:.0f} MB; reading them at once "
          f"(flatten) {fig['flatten_at_once']:.0f} MB; export/at-once {fig['export'] / fig['flatten_at_once']:.2f} "
          f"(floor: export < {FLOOR_MB:.0f} MB)")
    print(f"export {n_deep:,} interval values of one activation: peak RSS {fig['export_deep']:.0f} MB "
          f"({fig['export_deep_s']:.1f} s)")
    print(f"store show exp:1 of that activation (--limit 100): peak RSS {fig['show']:.0f} MB, {fig['show_s']:.2f} s "
          "(was 4 min and 1.3 GB)")
    return fig


if __name__ == "__main__":
    main()
