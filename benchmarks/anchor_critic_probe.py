"""Issue 42's question "what stands between": does the anchored critic point the correction the
right way? For states a trained member visits, compare what its critic says about the correction u
(Q(s, u), the min of the twins, on a grid of u) with what u actually earns. To measure that, play u
at the state, then follow the member's own deterministic policy to the episode's end. This is done
over the same R demand continuations for every u (common random numbers, Newsvendor's demand
stream reseeded). Both the discounted return at the member's gamma (what its critic estimates, on
the scaled reward) and the undiscounted return in env units (what fitness and the user count) are
shown.

    python benchmarks/anchor_critic_probe.py RUN [--states 12] [--continuations 64] [--member best]

For each state it prints u* by the critic, by the discounted return, and by the undiscounted one,
plus the slope of each at the member's own u (per unit of u). The last line counts the states
where the critic's slope has the sign of the real one. Newsvendor only (the probe reseeds its
demand RNG).
"""
from __future__ import annotations

import argparse
import copy

import numpy as np
import torch

from aactool import checkpoint as ckpt
from aactool.population import critic_layout, mlp_forward

GRID = np.linspace(-1.0, 1.0, 9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--states", type=int, default=12)
    ap.add_argument("--continuations", type=int, default=64)
    ap.add_argument("--member", default="best")
    ap.add_argument("--seed", type=int, default=2**31)
    args = ap.parse_args()
    from aac_orgym._config import make_rng

    pop = ckpt.load_population(args.run)
    final = ckpt.load_state(pop.path / ckpt.FINAL, "final population")
    fit = np.asarray(pop.fitness, dtype=float)
    m = int(np.nanargmax(fit)) if args.member == "best" else int(args.member)
    hp = pop.hparams[m]
    gamma, k = 1.0 - float(np.exp(hp["g"])), int(hp["k"])
    actor = pop.layout.layers(pop.actor[m:m + 1].float())
    clay = critic_layout(pop.obs_dim, pop.act_dim, pop.hidden)
    critic = clay.layers(torch.as_tensor(final["critic"][m:m + 1]).float())
    rs = float(final["reward_scale"])

    def act(obs) -> np.ndarray:
        with torch.no_grad():
            out = mlp_forward(torch.as_tensor(obs, dtype=torch.float32)[None, None], actor)[0, 0]
        return torch.tanh(out[:pop.act_dim]).numpy()

    def q(obs, us) -> np.ndarray:
        x = torch.cat([torch.as_tensor(obs, dtype=torch.float32).expand(len(us), -1),
                       torch.as_tensor(us, dtype=torch.float32)[:, None]], dim=1)
        with torch.no_grad():
            out = mlp_forward(x[None].expand(2, -1, -1), critic)  # [2, B, 1]
        return out.min(dim=0).values[:, 0].numpy()

    def rollout(env, u0: float):
        disc, raw, g, first = 0.0, 0.0, 1.0, True
        obs = env._last
        while True:
            u = np.array([u0]) if first else act(obs)
            first = False
            obs, rewards, term, trunc, info = env.step(u)
            n = info["n_steps"]
            disc += g * float(sum(rewards[j] * gamma ** j for j in range(n)))
            g *= gamma ** n
            raw += info["raw_return"]
            if term or trunc:
                return disc, raw

    env = pop.make_env()
    env.set_k(k)
    rng = np.random.default_rng(args.seed)
    agree, rows = 0, []
    print(f"{pop.path}: member {m} (k {k}, gamma {gamma:.3f}, fitness {fit[m]:.4g}); {args.states} states, "
          f"{args.continuations} continuations per u; u grid {GRID.tolist()}")
    print(f"{'state':>5} {'t':>3} {'u(member)':>9} | {'u* critic':>9} {'u* disc':>8} {'u* undisc':>9} | "
          f"{'dQ/du':>8} {'dG/du':>8} {'dR/du (env units)':>17}")
    for i in range(args.states):
        obs, _ = env.reset(seed=int(rng.integers(0, 2**31 - 1)))
        t_stop = int(rng.integers(5, 25))
        t = 0
        while t < t_stop:  # the member plays into the episode
            obs, _, _, _, info = env.step(act(obs))
            t += info["n_steps"]
        env._last = obs
        u_m = float(act(obs)[0])
        qs = q(obs, GRID)
        seeds = rng.integers(0, 2**31 - 1, size=args.continuations)
        G = np.zeros((len(GRID), len(seeds)))
        R = np.zeros_like(G)
        for a, u in enumerate(GRID):
            for r, s in enumerate(seeds):
                twin = copy.deepcopy(env)
                twin.env.unwrapped._rs = make_rng(int(s))
                twin._last = obs
                G[a, r], R[a, r] = rollout(twin, float(u))
        g_mean, r_mean = G.mean(1), R.mean(1)
        # slopes at the member's own u, from the neighbouring grid points (paired across u by CRN)
        j = int(np.clip(np.searchsorted(GRID, u_m), 1, len(GRID) - 1))
        du = GRID[j] - GRID[j - 1]
        slope = [(v[j] - v[j - 1]) / du for v in (qs, g_mean, r_mean)]
        agree += int(np.sign(slope[0]) == np.sign(slope[1]))
        rows.append(slope)
        print(f"{i:>5} {t:>3} {u_m:>9.3f} | {GRID[qs.argmax()]:>9.2f} {GRID[g_mean.argmax()]:>8.2f} "
              f"{GRID[r_mean.argmax()]:>9.2f} | {slope[0]:>8.4f} {slope[1]:>8.4f} {slope[2]:>17.1f}")
    print(f"critic's slope has the real discounted return's sign at {agree} of {args.states} states; reward scale {rs:g}")


if __name__ == "__main__":
    main()
