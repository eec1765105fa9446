"""Wall time of a study profile on a local Ray runtime of 1 and of 2 CPUs, and the ratio.

    python bench/study_speed.py --data PATH --profile smoke --out /tmp/bench_study [-- extra args]

Runs ``python -m fitting.study`` twice (``--cpus 1``, ``--cpus 2``) into fresh folders and
prints, from each study.json: the driver's wall time, the summed task wall and CPU time,
and the speed-up. On a machine shared with other jobs the CPU time is the stable figure.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path


def run(data: str, profile: str, out: Path, cpus: int, extra: list[str]) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "fitting.study", "--data", data, "--profile", profile, "--out", str(out),
           "--cpus", str(cpus), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"study failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return dict(json.loads((out / "study.json").read_text()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--out", required=True)
    ap.add_argument("extra", nargs="*", help="more fitting.study arguments (after --)")
    a = ap.parse_args()
    res = {}
    for cpus in (1, 2):
        st = run(a.data, a.profile, Path(a.out) / f"cpus{cpus}", cpus, a.extra)
        s = st["summary"]
        res[cpus] = st["wall_s"]
        print(f"{a.profile} profile, {cpus} CPU(s): wall {st['wall_s']:.1f} s, {len(st['tasks'])} tasks, "
              f"task wall {s['task_wall_s']:.1f} s, task CPU {s['task_cpu_s']:.1f} s")
    print(f"speed-up 2 CPUs / 1 CPU: {res[1] / res[2]:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
