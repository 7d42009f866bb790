"""What float32 denormals cost a long CPU run, and what flushing them (FTZ/DAZ) gives back: the
same aged population's training steps with denormals kept and flushed, side by side.

A long run's Adam moments of dead units decay into the denormal range (below 1.2e-38), where
x86 arithmetic is many times slower. This loads a run's checkpoint (its members, their Adam
state, its replay buffer and hyperparameters), then in fresh processes, alternately keeping and
flushing denormals (the mode must be set before torch's first parallel op), times
``PopulationLearner.train_step`` with the run's own counts, and the batched Adam step alone over
the critics. Prints one JSON line per process, then the ratios.

    python benchmarks/denormals.py [--checkpoint runs/paper/newsvendor-aac-500k/checkpoint.pt] \\
        [--steps 4] [--repeats 2] [--threads 2]

Needs a checkpoint of a long run (a fresh population has no denormals). Pause other training
first: this measures the machine.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "runs" / "paper" / "newsvendor-aac-500k" / "checkpoint.pt"


def denormal_share(t) -> float:
    """From the bits (exponent 0, mantissa not): a float comparison reads denormals as 0 under DAZ."""
    import torch
    bits = t.contiguous().view(torch.int32)
    return float((((bits & 0x7F800000) == 0) & ((bits & 0x007FFFFF) != 0)).float().mean())


def child(mode: str, checkpoint: str, steps: int, threads: int) -> dict:
    import torch
    torch.set_num_threads(threads)
    from aactool.hardware import flush_denormals
    flushed = flush_denormals() if mode == "flush" else (torch.set_flush_denormal(False) and False)
    import yaml

    from aactool.config import LearnerConfig
    from aactool.learner import PopulationLearner
    from aactool.replay import BatchSource, ReplayBuffer
    from aactool.streams import CounterDraws

    st = torch.load(checkpoint, map_location="cpu", weights_only=False)
    cfg = yaml.safe_load((Path(checkpoint).parent / "config.yaml").read_text())
    lcfg = LearnerConfig(hidden=cfg["hidden"], precision=cfg["precision"], device="cpu")
    M, obs_dim, act_dim = st["population"], st["obs_dim"], st["act_dim"]
    learner = PopulationLearner(M, obs_dim, act_dim, lcfg)
    learner.load_state_dict(st["learner"])
    buf = ReplayBuffer(int(st["buffer"]["size"]), obs_dim, act_dim, st["k_max"])
    buf.load_state_dict(st["buffer"])
    hp = st["state"]["hparams"]
    c, a = [int(h["c"]) for h in hp], [int(h["a"]) for h in hp]
    source, draws = BatchSource(buf, int(cfg["batch_size"])), CounterDraws(int(cfg["seed"]), range(M))
    before = {k: denormal_share(st["learner"][k]) for k in ("critic_opt.exp_avg", "critic_opt.exp_avg_sq",
                                                            "actor_opt.exp_avg")}
    learner.train_step(source, c, a, generator=draws, step=0)  # warm-up (plans, working copies)
    t0 = time.perf_counter()
    for i in range(steps):
        learner.train_step(source, c, a, generator=draws, step=1 + i)
    step_s = (time.perf_counter() - t0) / steps
    # the batched Adam step alone, over every critic row, with the moments as the run left them
    opt, grad = learner.critic_opt, torch.zeros_like(learner.critic)
    opt.load({k: st["learner"][f"critic_opt.{k}"] for k in ("exp_avg", "exp_avg_sq", "steps", "lr")})
    bits = st["learner"]["critic_opt.exp_avg"].view(torch.int32)
    live = (bits & 0x7F800000) != 0  # normal moments (a float comparison would read denormals as 0 under DAZ)
    grad[live] = 1e-3  # dead units (denormal moments) get no gradient, as in training
    opt.step(None, grad)
    t0 = time.perf_counter()
    for _ in range(10):
        opt.step(None, grad)
    adam_ms = (time.perf_counter() - t0) / 10 * 1e3
    return {"mode": mode, "flushed_all_threads": flushed, "threads": threads, "train_step_s": round(step_s, 4),
            "critic_adam_ms": round(adam_ms, 3), "sum_c": sum(c), "sum_a": sum(a), "epoch": st["epoch"],
            "steps_trained": st["steps"], "denormal_share_at_checkpoint": {k: round(v, 4) for k, v in before.items()}}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=str(DEFAULT))
    ap.add_argument("--steps", type=int, default=4, help="timed training steps per process")
    ap.add_argument("--repeats", type=int, default=2, help="processes per mode, alternating")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--child", choices=["keep", "flush"], help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help="also append the JSON lines here")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.checkpoint, args.steps, args.threads)))
        return
    if not Path(args.checkpoint).exists():
        raise SystemExit(f"no checkpoint at {args.checkpoint}: pass --checkpoint of a long run's checkpoint.pt")
    rows = []
    for _ in range(args.repeats):
        for mode in ("keep", "flush"):
            out = subprocess.run([sys.executable, __file__, "--child", mode, "--checkpoint", args.checkpoint,
                                  "--steps", str(args.steps), "--threads", str(args.threads)],
                                 capture_output=True, text=True, check=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            print(json.dumps(rows[-1]), flush=True)
    med = {m: {k: statistics.median(r[k] for r in rows if r["mode"] == m) for k in ("train_step_s", "critic_adam_ms")}
           for m in ("keep", "flush")}
    summary = {"summary": True, "train_step_speedup": round(med["keep"]["train_step_s"] / med["flush"]["train_step_s"], 2),
               "critic_adam_speedup": round(med["keep"]["critic_adam_ms"] / med["flush"]["critic_adam_ms"], 2),
               "median": med}
    print(json.dumps(summary))
    if args.out:
        with open(args.out, "a") as f:
            f.write("".join(json.dumps(r) + "\n" for r in rows + [summary]))


if __name__ == "__main__":
    main()
