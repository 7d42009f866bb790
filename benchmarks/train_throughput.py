"""Training throughput (uses internals: aactool.trainer.Trainer, aactool.learner.PopulationLearner).

Four modes, each printing JSON lines (the first: the machine, its measured GEMM GFLOP/s):

* ``--mode train`` (the default): the real ``Trainer`` against a per-member loop, in one process.
  For each (shape, precision) it runs ``Trainer.run`` for one short epoch of a fixed, seeded
  population (seed 0: the same hyperparameters, so the same sum of c and sum of a, every run):
  collection, learning and the epoch's fitness evaluation, all through the code ``aac train``
  uses. Beside it, in the same process, a per-member ``nn.Module`` + ``torch.optim.Adam`` loop
  does the same member-updates (each member its own c_i critic and a_i actor updates) at the same
  shape and precision. One line per configuration with training steps/s, member-updates/s, the
  evaluation's cost, the projected rate at the paper's epoch length, and the ratio to the loop;
  ratios hold on a noisy machine where absolute times wander.
* ``--mode learner``: the learner alone, the per-member loop against the batched engine on the
  same batch source; one line per (shape, SR variant, implementation, precision) with
  member-critic-updates/s and member-actor-updates/s and the fraction of the GEMM peak reached.
* ``--mode profile``: where a training step's time goes: the torch profiler's op table for
  ``learn()`` of the real Trainer at one shape and precision. Pause any background run first
  (``kill -STOP``): the table is per-op CPU time.
* ``--mode lanes``: two 1-thread trainings side by side against one 2-thread training (each a
  ``--mode train`` epoch in its own process under ``OMP_NUM_THREADS``): is a 2-core machine better
  used by two runs at one thread each, or by one run at two? One line per job and a summary, the
  two lanes' summed steps/s over the 2-thread job's. Run it with no other job on the machine.

    python benchmarks/train_throughput.py                      # newsvendor and dmc, fp32 and bf16
    python benchmarks/train_throughput.py --shapes newsvendor --precisions bf16 --steps 30
    python benchmarks/train_throughput.py --mode learner --seconds 2 --shapes newsvendor
    python benchmarks/train_throughput.py --mode profile --shapes newsvendor --precisions bf16 --steps 3
    python benchmarks/train_throughput.py --mode lanes --shapes newsvendor --precisions bf16 --repeats 2

The ``dmc`` shape (batch 512, obs 24 + k, act 6) is dmc:walker-run; it needs the aac-dmc plugin.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from aactool.api import build_config
from aactool.hardware import cpu_flags  # noqa: F401  (gpu_check reads it from here too)
from aactool.hardware import flush_denormals
from aactool.learner import Batch, LearnerConfig, PopulationLearner
from aactool.trainer import Callbacks, Trainer, write_config

LEARNER_SHAPES = {  # --mode learner: population, batch, obs (incl. the k feature), act
    "newsvendor": dict(P=20, B=128, obs=11, act=1, K=5),
    "dmc": dict(P=20, B=512, obs=25, act=6, K=15),
}
HIDDEN = 256


class BatchPool:
    """Pre-made random transitions; a sample is a random slice (cheap, the same for both sides)."""

    def __init__(self, P, B, obs, act, K, n=8, seed=0):
        g = torch.Generator().manual_seed(seed)
        N = n * B
        self.B = B
        self.obs = torch.randn(P, N, obs, generator=g)
        self.next_obs = torch.randn(P, N, obs, generator=g)
        self.action = torch.rand(P, N, act, generator=g) * 2 - 1
        self.reward = torch.randn(P, N, K, generator=g)
        self.n = torch.randint(1, K + 1, (P, N), generator=g).float()
        self.term = torch.zeros(P, N)
        self.i = 0

    def sample(self, idx):
        s = slice(self.i * self.B, (self.i + 1) * self.B)
        self.i = (self.i + 1) % (self.obs.shape[1] // self.B)
        rows = slice(None) if idx is None else idx
        return Batch(self.obs[rows, s], self.action[rows, s], self.reward[rows, s], self.n[rows, s],
                     self.term[rows, s], self.next_obs[rows, s])


def mlp(i, o):
    return nn.Sequential(nn.Linear(i, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, o))


class LoopMember:
    """The straightforward implementation: one set of nn.Modules and Adams per member."""

    def __init__(self, obs, act, sr=True):
        self.sr = sr
        self.actor = mlp(obs, 2 * act)
        self.q = nn.ModuleList([mlp(obs + act, 1), mlp(obs + act, 1)])
        self.anchor = copy.deepcopy(self.q)
        self.log_alpha = torch.tensor([math.log(0.1)], requires_grad=True)
        self.aopt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.copt = torch.optim.Adam(self.q.parameters(), lr=3e-4)
        self.alopt = torch.optim.Adam([self.log_alpha], lr=1e-4, betas=(0.5, 0.999))
        self.gamma, self.H, self.act = 0.99, -float(act), act

    def sample(self, obs):
        mu, log_std = self.actor(obs).chunk(2, -1)
        log_std = log_std.clamp(-10, 2)
        eps = torch.randn_like(mu)
        u = mu + log_std.exp() * eps
        logp = (-0.5 * eps ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), logp

    def critic_update(self, b: Batch):
        with torch.no_grad():
            a2, logp2 = self.sample(b.next_obs)
        x2 = torch.cat([b.next_obs, a2], -1)
        with torch.set_grad_enabled(self.sr):
            qn = [q(x2).squeeze(-1) for q in self.q]
        with torch.no_grad():
            K = b.reward.shape[-1]
            disc = self.gamma ** torch.arange(K, dtype=torch.float32)
            y = (b.reward * disc).sum(-1) + self.gamma ** b.n_steps * (1 - b.terminated) * (
                torch.min(qn[0], qn[1]).detach() - self.log_alpha.exp() * logp2)
            qa = [q(x2).squeeze(-1) for q in self.anchor] if self.sr else None
        x = torch.cat([b.obs, b.action], -1)
        loss = sum(F.mse_loss(q(x).squeeze(-1), y) for q in self.q)
        if self.sr:
            loss = loss + sum(F.mse_loss(n, a) for n, a in zip(qn, qa))
        self.copt.zero_grad()
        loss.backward()
        self.copt.step()

    def actor_update(self, b: Batch):
        a, logp = self.sample(b.obs)
        x = torch.cat([b.obs, a], -1)
        q = torch.min(self.q[0](x), self.q[1](x)).squeeze(-1)
        loss = (self.log_alpha.exp().detach() * logp - q).mean()
        self.aopt.zero_grad()
        loss.backward()
        self.aopt.step()
        aloss = -(self.log_alpha * (logp.detach() + self.H)).mean()
        self.alopt.zero_grad()
        aloss.backward()
        self.alopt.step()


def timed(fn, seconds: float) -> tuple[int, float]:
    fn()  # warm-up
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        n += 1
    return n, time.perf_counter() - start


def bench_loop(shape, seconds, precision, sr):
    P = shape["P"]
    pool = BatchPool(P, shape["B"], shape["obs"], shape["act"], shape["K"])
    members = [LoopMember(shape["obs"], shape["act"], sr=sr == "step") for _ in range(P)]
    ctx = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if precision == "bf16" else None

    def run(kind):
        def f():
            b = pool.sample(None)
            for i, m in enumerate(members):
                bi = Batch(*(t[i] for t in b))
                if ctx:
                    with ctx():
                        getattr(m, kind)(bi)
                else:
                    getattr(m, kind)(bi)
        return f

    nc, tc = timed(run("critic_update"), seconds)
    na, ta = timed(run("actor_update"), seconds)
    return nc * P / tc, na * P / ta


def bench_engine(shape, seconds, precision, sr, rounds=5):
    P = shape["P"]
    pool = BatchPool(P, shape["B"], shape["obs"], shape["act"], shape["K"])
    eng = PopulationLearner(P, shape["obs"], shape["act"],
                            LearnerConfig(hidden=HIDDEN, precision=precision, sr_anchor=sr, device="cpu"))
    zeros, full = [0] * P, [rounds] * P
    nc, tc = timed(lambda: eng.train_step(pool.sample, full, zeros), seconds)
    na, ta = timed(lambda: eng.train_step(pool.sample, zeros, full), seconds)
    return nc * P * rounds / tc, na * P * rounds / ta


def critic_update_flops(shape, sr):
    """Matmul FLOPs of one member's critic update. SR: forward+backward of the twin critics on
    2B rows [(s,a); (s',a')], anchor forward on B rows, actor forward on B rows. none: forward+
    backward on B rows, no-grad forward on B rows, actor forward on B rows."""
    B, o, a, h = shape["B"], shape["obs"], shape["act"], HIDDEN
    critic = (o + a) * h + h * h + h
    actor = o * h + h * h + h * 2 * a
    fwd = 2 * B * critic * 2  # twin critics, 2 flops per MAC, B rows
    if sr == "step":
        return 3 * fwd * 2 + fwd + 2 * B * actor
    return 3 * fwd + fwd + 2 * B * actor


def gemm_gflops(dtype, seconds=1.0, n=1024):
    a = torch.randn(n, n).to(dtype)
    b = torch.randn(n, n).to(dtype)
    k, t = timed(lambda: a @ b, seconds)
    return 2 * n ** 3 * k / t / 1e9


def bench_configuration(name, sr, precisions, seconds, peak):
    """Loop and engine side by side for one shape and SR variant, each precision."""
    shape = LEARNER_SHAPES[name]
    base = {}
    for prec in precisions:
        for impl, fn in (("loop", bench_loop), ("engine", bench_engine)):
            c, a = fn(shape, seconds, prec, sr)
            row = {"shape": name, **shape, "sr_anchor": sr, "impl": impl, "precision": prec,
                   "critic_updates_per_s": round(c, 1), "actor_updates_per_s": round(a, 1)}
            if impl == "engine":
                row["critic_speedup_vs_loop"] = round(c / base[prec][0], 2)
                row["actor_speedup_vs_loop"] = round(a / base[prec][1], 2)
                row["critic_fraction_of_gemm_peak"] = round(c * critic_update_flops(shape, sr) / 1e9 / peak[prec], 3)
                if prec != "fp32" and "fp32_engine" in base:
                    row["critic_speedup_vs_engine_fp32"] = round(c / base["fp32_engine"], 2)
                base[f"{prec}_engine"] = c
            else:
                base[prec] = (c, a)
            print(json.dumps(row), flush=True)


SHAPES = {  # domain and the paper's epoch length (training steps) for the projection
    "newsvendor": dict(domain="newsvendor", epoch_steps=500),
    "dmc": dict(domain="dmc:walker-run", epoch_steps=1000),
}


TARGETS = {("newsvendor", "bf16"): 0.5, ("newsvendor", "fp32"): 0.75, ("dmc", "bf16"): 0.6, ("dmc", "fp32"): 0.85}
"""The fraction of the GEMM-only ceiling a training step should reach."""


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


def profile_step(shape: str, precision: str, steps: int = 3, rows: int = 25) -> None:
    """``--mode profile``: seconds per ``learn()`` and the profiler's op table, sorted by self CPU time."""
    from torch.profiler import ProfilerActivity, profile

    layers = [{"domain": SHAPES[shape]["domain"], "seed": 0, "precision": precision,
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
        for _ in range(steps):
            t.learn()
        dt = (time.perf_counter() - t0) / steps
        print(f"{shape} {precision}: {dt:.3f} s/step, sum c={sum(c)} sum a={sum(a)}, "
              f"{(sum(c) + sum(a)) / dt:.0f} member-updates/s, {torch.get_num_threads()} threads")
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(steps):
                t.learn()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows))
        t.close()


def _lane_job(threads: int, shape: str, precision: str, steps: int) -> subprocess.Popen:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--shapes", shape, "--precisions", precision,
           "--steps", str(steps), "--loop-steps", "0"]
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def _lane_rate(proc: subprocess.Popen) -> float:
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"train_throughput.py failed (exit {proc.returncode})")
    lines = [json.loads(x) for x in out.strip().splitlines()]
    machine, rec = lines[0], lines[-1]  # the machine line (threads torch used), then the result
    print(json.dumps({"threads": machine["threads"], "train_steps_per_s": rec["train_steps_per_s"],
                      "amx_bf16": machine.get("amx_bf16")}), flush=True)
    return rec["train_steps_per_s"]


def lanes(shape: str, precision: str, steps: int, repeats: int) -> None:
    """``--mode lanes``: rounds of (2-thread job, two 1-thread jobs at once, 2-thread job)."""
    ratios = []
    for _ in range(repeats):
        before = _lane_rate(_lane_job(2, shape, precision, steps))
        jobs = [_lane_job(1, shape, precision, steps), _lane_job(1, shape, precision, steps)]
        both = sum(_lane_rate(p) for p in jobs)
        after = _lane_rate(_lane_job(2, shape, precision, steps))
        ratios.append(both / ((before + after) / 2))
    print(json.dumps({"shape": shape, "precision": precision, "cores": os.cpu_count(),
                      "lanes_over_one_2_thread_job": [round(r, 3) for r in ratios]}))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", default="train", choices=("train", "learner", "profile", "lanes"))
    ap.add_argument("--shapes", default="newsvendor,dmc", help="profile, lanes: the first one")
    ap.add_argument("--precisions", default="fp32,bf16", help="profile, lanes: the first one")
    ap.add_argument("--steps", type=int, default=None,
                    help="training steps of the Trainer's epoch (train, lanes: 20) or profiled steps (profile: 3)")
    ap.add_argument("--loop-steps", type=int, default=3,
                    help="train: training steps of the per-member loop (0: no loop, e.g. on a GPU)")
    ap.add_argument("--device", default="cpu", help="train: cpu or cuda")
    ap.add_argument("--seconds", type=float, default=3.0, help="learner: time per measurement")
    ap.add_argument("--sr", default="step,none", help="learner: self-regularizer variants, step (AAC default), none")
    ap.add_argument("--rows", type=int, default=25, help="profile: rows of the op table")
    ap.add_argument("--repeats", type=int, default=1, help="lanes: rounds of (2-thread, two 1-thread lanes, 2-thread)")
    args = ap.parse_args()
    shapes, precisions = args.shapes.split(","), args.precisions.split(",")
    flush_denormals()  # as `aac train` does, before torch's first parallel op (the loop gets it too)
    if args.mode == "profile":
        return profile_step(shapes[0], precisions[0], args.steps or 3, args.rows)
    if args.mode == "lanes":
        return lanes(shapes[0], precisions[0], args.steps or 20, args.repeats)
    peak = {"fp32": gemm_gflops(torch.float32), "bf16": gemm_gflops(torch.bfloat16)}
    print(json.dumps({"gemm_gflops": {k: round(v, 1) for k, v in peak.items()},
                      "threads": torch.get_num_threads(), "torch": torch.__version__, "device": args.device,
                      **cpu_flags()}), flush=True)
    if args.mode == "learner":
        for name in shapes:
            for sr in args.sr.split(","):
                bench_configuration(name, sr, precisions, args.seconds, peak)
        return
    for row in measure(shapes, precisions, args.steps or 20, args.loop_steps, args.device):
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
