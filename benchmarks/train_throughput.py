"""End-to-end training throughput: the real ``Trainer`` against a per-member loop, in one process.

For each (shape, precision) it runs ``Trainer.run`` for one short epoch of a fixed, seeded
population (seed 0: the same hyperparameters, so the same sum of c and sum of a, every run):
collection, learning and the epoch's fitness evaluation, all through the code ``aac train``
uses. Beside it, in the same process, a per-member ``nn.Module`` + ``torch.optim.Adam`` loop does
the same member-updates (each member its own c_i critic and a_i actor updates) at the same
shape and precision. It prints one JSON line per configuration with training steps/s,
member-updates/s, the evaluation's cost, the projected rate at the paper's epoch length, and
the ratio to the loop; ratios hold on a noisy machine where absolute times wander.

    python benchmarks/train_throughput.py                      # newsvendor and dmc, fp32 and bf16
    python benchmarks/train_throughput.py --shapes newsvendor --precisions bf16 --steps 30

The ``dmc`` shape (batch 512, obs 24 + k, act 6) is dmc:walker-run; it needs the aac-dmc plugin.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_throughput import HIDDEN, BatchPool, LoopMember, critic_update_flops, gemm_gflops  # noqa: E402

from aactool.api import build_config  # noqa: E402
from aactool.hardware import cpu_flags  # noqa: E402,F401  (gpu_check reads it from here too)
from aactool.hardware import flush_denormals  # noqa: E402
from aactool.learner import Batch  # noqa: E402
from aactool.trainer import Callbacks, Trainer, write_config  # noqa: E402

SHAPES = {  # domain and the paper's epoch length (training steps) for the projection
    "newsvendor": dict(domain="newsvendor", epoch_steps=500),
    "dmc": dict(domain="dmc:walker-run", epoch_steps=1000),
}


TARGETS = {("newsvendor", "bf16"): 0.5, ("newsvendor", "fp32"): 0.75, ("dmc", "bf16"): 0.6, ("dmc", "fp32"): 0.85}
"""The fraction of the GEMM-only ceiling a training step should reach (issue 23)."""


def run_trainer(shape: str, precision: str, steps: int, compile_mode: str | None = None, device: str = "cpu",
                cuda_graphs: bool = True) -> dict:
    spec = SHAPES[shape]
    layers = [{"domain": spec["domain"], "seed": 0, "precision": precision, "device": device,
               "total_steps": 20 * steps, "epoch_steps": steps, "warmup_steps": 2000,
               "buffer_size": 100_000, "cuda_graphs": cuda_graphs}]
    cfg, domain = build_config(layers)
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp)
        write_config(run_dir, cfg)
        trainer = Trainer(cfg, domain, run_dir, Callbacks(on_step=lambda p: stamps.append(time.perf_counter())))
        c, a = trainer.counts()
        record = trainer.run(stop_after_epoch=1)
    step_times = [t1 - t0 for t0, t1 in zip(stamps, stamps[1:])]
    per_step = statistics.median(step_times)
    eval_s = max(0.0, record["epoch_seconds"] - sum(step_times) - per_step)  # epoch minus its steps
    paper = spec["epoch_steps"]
    return {"sum_c": sum(c), "sum_a": sum(a), "batch": cfg.batch_size, "population": cfg.population,
            "obs_dim": trainer.obs_dim, "act_dim": trainer.act_dim, "counts": (c, a),
            "train_steps_per_s": 1.0 / per_step, "member_updates_per_s": (sum(c) + sum(a)) / per_step,
            "eval_seconds": eval_s,
            "paper_epoch_steps_per_s": paper / (paper * per_step + eval_s)}


def actor_update_flops(B: int, o: int, a: int, h: int = HIDDEN) -> int:
    """Matmul FLOPs of one actor update: actor forward + backward on B rows, twin critics forward
    + input-gradient backward (no weight gradients) on B rows."""
    actor = o * h + h * h + h * 2 * a
    critic = (o + a) * h + h * h + h
    return 3 * 2 * B * actor + 2 * (2 * B * critic * 2)


def batched_gemm_gflops(dtype, G: int = 32, rows: int = 256, seconds: float = 1.0, device: str = "cpu") -> float:
    """The rate of the learner's dominant GEMM: a [G, rows, 256] x [G, 256, 256] batched matmul."""
    x, w = (torch.randn(G, rows, HIDDEN).to(device, dtype), torch.randn(G, HIDDEN, HIDDEN).to(device, dtype))
    sync = torch.cuda.synchronize if str(device).startswith("cuda") else (lambda: None)
    torch.bmm(x, w)
    sync()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        torch.bmm(x, w)
        n += 1
    sync()
    return 2 * G * rows * HIDDEN * HIDDEN * n / (time.perf_counter() - start) / 1e9


def gemm_floor_steps_per_s(info: dict, precision: str, device: str = "cpu") -> tuple[float, float]:
    """Training steps/s if the step were nothing but its matmuls at the measured batched rate."""
    shape = dict(B=info["batch"], obs=info["obs_dim"], act=info["act_dim"])
    c, a = info["counts"]
    flops = sum(c) * critic_update_flops(shape, "step") + sum(a) * actor_update_flops(
        info["batch"], info["obs_dim"], info["act_dim"])
    rate = batched_gemm_gflops(torch.bfloat16 if precision == "bf16" else torch.float32, device=device)
    return rate, rate * 1e9 / flops


def run_loop(info: dict, precision: str, steps: int) -> float:
    """Seconds per training step of the per-member loop doing the same member-updates."""
    P, B, O, A = info["population"], info["batch"], info["obs_dim"], info["act_dim"]
    c, a = info["counts"]
    pool = BatchPool(P, B, O, A, K=5)
    members = [LoopMember(O, A, sr=True) for _ in range(P)]

    def step():
        for i, m in enumerate(members):
            m.anchor.load_state_dict(m.q.state_dict())  # SR anchor: the critics at step start
            for kind, n in (("critic_update", c[i]), ("actor_update", a[i])):
                for _ in range(n):
                    b = pool.sample(None)
                    bi = Batch(*(t[i] for t in b))
                    if precision == "bf16":
                        with torch.autocast("cpu", dtype=torch.bfloat16):
                            getattr(m, kind)(bi)
                    else:
                        getattr(m, kind)(bi)

    step()  # warm-up
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        step()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shapes", default="newsvendor,dmc")
    ap.add_argument("--precisions", default="fp32,bf16")
    ap.add_argument("--steps", type=int, default=20, help="training steps of the Trainer's epoch")
    ap.add_argument("--loop-steps", type=int, default=3,
                    help="training steps of the per-member loop (0: no loop, e.g. on a GPU)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    args = ap.parse_args()
    flush_denormals()  # as `aac train` does, before torch's first parallel op (the loop gets it too)
    print(json.dumps({"gemm_gflops": {p: round(gemm_gflops(d), 1) for p, d in
                                      (("fp32", torch.float32), ("bf16", torch.bfloat16))},
                      "threads": torch.get_num_threads(), "torch": torch.__version__, "device": args.device,
                      **cpu_flags()}), flush=True)
    for row in measure(args.shapes.split(","), args.precisions.split(","), args.steps, args.loop_steps, args.device):
        print(json.dumps(row), flush=True)


def measure(shapes, precisions, steps: int, loop_steps: int, device: str = "cpu"):
    """One row per (shape, precision): the Trainer's rate, its fraction of the GEMM-only ceiling
    against the target, on CUDA the same epoch without CUDA graphs beside it, and
    (loop_steps > 0) the per-member loop's rate beside it. ``tf32`` is fp32 with TF32 matmuls
    (CUDA)."""
    for shape in shapes:
        for prec in precisions:
            torch.backends.cuda.matmul.allow_tf32 = prec == "tf32"
            base = "fp32" if prec == "tf32" else prec
            info = run_trainer(shape, base, steps, device=device)
            rate, floor = gemm_floor_steps_per_s(info, base, device)
            info.update(batched_gemm_gflops=rate, gemm_floor_steps_per_s=floor,
                        fraction_of_gemm_floor=info["train_steps_per_s"] / floor)
            counts = info["counts"]
            target = TARGETS.get((shape, base))
            row = {"shape": shape, "precision": prec, **{k: round(v, 3) if isinstance(v, float) else v
                                                        for k, v in info.items() if k != "counts"},
                   "target_fraction": target, "target_met": target is not None
                   and info["fraction_of_gemm_floor"] >= target}
            if device.startswith("cuda"):  # the same epoch eagerly: what the captured step buys
                eager = run_trainer(shape, base, steps, device=device, cuda_graphs=False)["train_steps_per_s"]
                row.update(eager_train_steps_per_s=round(eager, 3),
                           graphs_speedup=round(info["train_steps_per_s"] / eager, 2))
            if loop_steps > 0:
                loop_s = run_loop(info, base, loop_steps)
                row.update(loop_train_steps_per_s=round(1.0 / loop_s, 3),
                           loop_member_updates_per_s=round((sum(counts[0]) + sum(counts[1])) / loop_s, 1),
                           speedup_vs_loop=round(info["train_steps_per_s"] * loop_s, 2))
            yield row


if __name__ == "__main__":
    main()
