"""Two 1-thread trainings side by side against one 2-thread training, on the same machine in
one sitting: is a 2-core machine better used by two runs at one thread each, or by one run at
two? Each training is ``train_throughput.py`` (one short epoch of the real ``Trainer``, seeded,
so every job does the same member-updates) in its own process under ``OMP_NUM_THREADS``.

    python benchmarks/thread_lanes.py [--shape newsvendor] [--precision bf16] [--steps 20] [--repeats 2]

Prints one JSON line per job and one summary: the two lanes' summed steps/s over the 2-thread
job's (the mean of its runs before and after the lanes). Run it with no other job on the machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def job(threads: int, args) -> subprocess.Popen:
    cmd = [sys.executable, str(HERE / "train_throughput.py"), "--shapes", args.shape, "--precisions",
           args.precision, "--steps", str(args.steps), "--loop-steps", "0"]
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def rate(proc: subprocess.Popen) -> float:
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"train_throughput.py failed (exit {proc.returncode})")
    lines = [json.loads(x) for x in out.strip().splitlines()]
    machine, rec = lines[0], lines[-1]  # the machine line (threads torch used), then the result
    print(json.dumps({"threads": machine["threads"], "train_steps_per_s": rec["train_steps_per_s"],
                      "amx_bf16": machine.get("amx_bf16")}), flush=True)
    return rec["train_steps_per_s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shape", default="newsvendor")
    ap.add_argument("--precision", default="bf16")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=1, help="rounds of (2-thread, two 1-thread lanes, 2-thread)")
    args = ap.parse_args()
    ratios = []
    for _ in range(args.repeats):
        before = rate(job(2, args))
        lanes = [job(1, args), job(1, args)]
        both = sum(rate(p) for p in lanes)
        after = rate(job(2, args))
        ratios.append(both / ((before + after) / 2))
    print(json.dumps({"shape": args.shape, "precision": args.precision, "cores": os.cpu_count(),
                      "lanes_over_one_2_thread_job": [round(r, 3) for r in ratios]}))


if __name__ == "__main__":
    main()
