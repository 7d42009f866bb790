"""Where a training step's time goes: the torch profiler's op table for ``learn()`` of the real
Trainer (the members as ``aac train`` builds them), at a shape of train_throughput.py.

    python benchmarks/profile_step.py --shape newsvendor --precision bf16 [--steps 3] [--rows 25]

Pause any background run first (``kill -STOP``): the table is per-op CPU time.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_throughput import SHAPES  # noqa: E402

from aactool.api import build_config  # noqa: E402
from aactool.trainer import Trainer, write_config  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shape", default="newsvendor", choices=sorted(SHAPES))
    ap.add_argument("--precision", default="bf16")
    ap.add_argument("--steps", type=int, default=3, help="profiled training steps")
    ap.add_argument("--rows", type=int, default=25)
    args = ap.parse_args()
    layers = [{"domain": SHAPES[args.shape]["domain"], "seed": 0, "precision": args.precision,
               "total_steps": 20 * 100, "epoch_steps": 100, "warmup_steps": 2000, "buffer_size": 100_000}]
    cfg, domain = build_config(layers)
    with tempfile.TemporaryDirectory() as tmp:
        write_config(Path(tmp), cfg)
        t = Trainer(cfg, domain, Path(tmp))
        t.start(resume=False)
        t.begin_epoch()
        c, a = t.counts()
        for _ in range(2):  # the plan and the allocator settle
            t.collect()
            t.learn()
        t0 = time.perf_counter()
        for _ in range(args.steps):
            t.learn()
        dt = (time.perf_counter() - t0) / args.steps
        print(f"{args.shape} {args.precision}: {dt:.3f} s/step, sum c={sum(c)} sum a={sum(a)}, "
              f"{(sum(c) + sum(a)) / dt:.0f} member-updates/s, {torch.get_num_threads()} threads")
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(args.steps):
                t.learn()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows))
        t.close()


if __name__ == "__main__":
    main()
