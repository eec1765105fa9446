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


def show(label: str, st: dict) -> float:
    s = st["summary"]
    print(f"{label}: wall {st['wall_s']:.1f} s, {len(st['tasks'])} tasks, "
          f"task wall {s['task_wall_s']:.1f} s, task CPU {s['task_cpu_s']:.1f} s "
          f"(Ray CPUs {st.get('ray', {}).get('cpus')})")
    kinds: dict[str, list[float]] = {}
    for t in st["tasks"].values():
        k = kinds.setdefault(t.get("kind", "?"), [0, 0.0, 0.0])
        k[0] += 1
        k[1] += float(t.get("wall_s") or 0.0)
        k[2] += float(t.get("cpu_s") or 0.0)
    print("    " + "; ".join(f"{k} {n:.0f} tasks wall {w:.0f} s CPU {c:.0f} s"
                          for k, (n, w, c) in kinds.items()))
    return float(st["wall_s"])


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--from":
        if len(sys.argv) != 4:
            raise SystemExit("usage: bench/study_speed.py --from DIR_1CPU DIR_2CPU")
        d1, d2 = Path(sys.argv[2]), Path(sys.argv[3])
        w1 = show(f"{d1} (1 CPU)", json.loads((d1 / "study.json").read_text()))
        w2 = show(f"{d2} (2 CPUs)", json.loads((d2 / "study.json").read_text()))
        same = json.loads((d1 / "results.json").read_text()) == json.loads((d2 / "results.json").read_text())
        print(f"speed-up 2 CPUs / 1 CPU: {w1 / w2:.2f}x; results.json equal: {same}")
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--out", required=True)
    ap.add_argument("extra", nargs="*", help="more fitting.study.run arguments (after --)")
    a = ap.parse_args()
    res = {}
    for cpus in (1, 2):
        st = run(a.data, a.profile, Path(a.out) / f"cpus{cpus}", cpus, a.extra)
        res[cpus] = show(f"{a.profile} profile, {cpus} CPU(s)", st)
    print(f"speed-up 2 CPUs / 1 CPU: {res[1] / res[2]:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
