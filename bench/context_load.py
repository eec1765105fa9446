"""Memory and time of loading a data set with context (issue 31: a DUT set with context loads
in under 1 GiB and under 10 s).

    .venv/bin/python -m data.extract --source dut --per-vehicle 0 --context --out /tmp/x/dut_all.csv
    .venv/bin/python bench/context_load.py /tmp/x/dut_all.csv [--repeats 3]

Each load runs in a fresh interpreter, so its peak resident memory is that of one process that
imports the loader and loads the set, nothing else: the peak (``ru_maxrss``) after the import
and after the load, and the load's wall time, with and without the context (``load_set(path,
context=False)``), the fastest of ``--repeats`` fresh runs. The same process then loads the set
again under ``tracemalloc``: the peak of the Python and numpy allocations during that load and
what the loaded set keeps. Prints the figures and whether both targets hold (peak RSS and wall
time of the load with context); exits 1 when one does not. A benchmark, not a test: the time
depends on what else the machine runs.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

MAX_RSS_MIB = 1024.0  # 1 GiB
MAX_LOAD_S = 10.0

_CHILD = r"""
import gc, json, resource, sys, time, tracemalloc
from data.canonical.load import load_set
with_context = sys.argv[2] == "1"
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
t0 = time.perf_counter()
s = load_set(sys.argv[1], context=with_context)
dt = time.perf_counter() - t0
rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
ctx = [p.context for p in s.pairs if p.context is not None]
fields = ("track_id", "kind", "t", "x", "y", "speed", "heading")
out = {"load_s": dt, "rss_import_mib": rss0, "rss_peak_mib": rss1,
       "pairs": len(s.pairs), "context_tracks": sum(c.n_tracks for c in ctx),
       "context_rows": sum(len(c) for c in ctx),
       "context_mib": sum(sum(getattr(c, f).nbytes for f in fields) for c in ctx) / 2**20}
del s, ctx
gc.collect()
tracemalloc.start()  # a second load, traced (tracing slows it: its time is not reported)
s = load_set(sys.argv[1], context=with_context)
traced, traced_peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
out.update(traced_kept_mib=traced / 2**20, traced_peak_mib=traced_peak / 2**20)
print(json.dumps(out))
"""


def measure(csv: Path, context: bool, repeats: int) -> dict[str, float]:
    """The fastest of ``repeats`` loads, each in a fresh interpreter."""
    runs = []
    for _ in range(repeats):
        out = subprocess.run([sys.executable, "-c", _CHILD, str(csv), "1" if context else "0"],
                             check=True, capture_output=True, text=True).stdout
        runs.append(json.loads(out.strip().splitlines()[-1]))
    return min(runs, key=lambda r: r["load_s"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("csv", type=Path, help="a canonical set with context (format v2)")
    ap.add_argument("--repeats", type=int, default=3, help="fresh loads per case; the fastest counts")
    a = ap.parse_args()
    sizes = {p.name: p.stat().st_size / 2**20 for p in sorted(a.csv.parent.glob(a.csv.stem + ".*"))}
    print("files: " + ", ".join(f"{n} {mib:.1f} MiB" for n, mib in sizes.items()))
    with_ctx = measure(a.csv, True, a.repeats)
    without = measure(a.csv, False, a.repeats)
    print(f"pairs {with_ctx['pairs']}, context tracks {with_ctx['context_tracks']}, "
          f"context rows {with_ctx['context_rows']} ({with_ctx['context_mib']:.1f} MiB of arrays)")
    for name, r in (("with context", with_ctx), ("without context", without)):
        print(f"{name:>16}: load {r['load_s']:.2f} s, peak RSS {r['rss_peak_mib']:.0f} MiB "
              f"({r['rss_import_mib']:.0f} MiB after the import); tracemalloc: peak "
              f"{r['traced_peak_mib']:.1f} MiB during the load, {r['traced_kept_mib']:.1f} MiB "
              "kept by the set")
    ok = with_ctx["rss_peak_mib"] < MAX_RSS_MIB and with_ctx["load_s"] < MAX_LOAD_S
    print(f"targets (< {MAX_RSS_MIB:.0f} MiB, < {MAX_LOAD_S:.0f} s): {'hold' if ok else 'MISSED'}")
    if not with_ctx["context_tracks"]:
        print("note: this set carries no context (extract it with --context)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
