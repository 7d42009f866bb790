"""Learner throughput: per-member nn.Module + torch.optim.Adam loop vs the batched engine.

Prints one JSON line per (shape, implementation, precision) with member-critic-updates/s and
member-actor-updates/s, plus the machine's measured GEMM GFLOP/s and the fraction of it the
engine reaches. Both sides do the same SAC work (self-regularized critic with an anchor, twin
critics, actor + alpha), on the same batch source, in the same process, so ratios are
meaningful on a noisy shared machine.

    python benchmarks/learner_throughput.py            # both shapes, fp32 and bf16
    python benchmarks/learner_throughput.py --seconds 2 --shapes newsvendor
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

from aactool.learner import Batch, LearnerConfig, PopulationLearner

SHAPES = {  # population, batch, obs (incl. the k feature), act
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


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    ap.add_argument("--shapes", default="newsvendor,dmc")
    ap.add_argument("--precisions", default="fp32,bf16")
    ap.add_argument("--sr", default="step,none", help="self-regularizer variants: step (AAC default), none")
    args = ap.parse_args()
    peak = {"fp32": gemm_gflops(torch.float32), "bf16": gemm_gflops(torch.bfloat16)}
    print(json.dumps({"gemm_gflops": {k: round(v, 1) for k, v in peak.items()},
                      "threads": torch.get_num_threads()}))
    for name in args.shapes.split(","):
        for sr in args.sr.split(","):
            bench_configuration(name, sr, args.precisions.split(","), args.seconds, peak)


def bench_configuration(name, sr, precisions, seconds, peak):
    """Loop and engine side by side for one shape and SR variant, each precision."""
    shape = SHAPES[name]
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


if __name__ == "__main__":
    main()
