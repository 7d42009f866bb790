"""What an anchored Newsvendor run's learned correction does, period by period.

For each count of periods left (the calendar feature, ``observe_periods_left=true``), the mean
and s.d. over fresh episodes of the policy's order divided by its anchor rule's order at the same
state: 1 is the rule itself, 0 orders nothing. The exact optimum orders nothing with five or fewer
periods left (those orders arrive after the end) and more than the rule just before.

    python benchmarks/correction_profile.py runs/anchor/NAME --episodes 100 --seed 2147488648

``--moves`` works on any anchored run with the calendar (the inventory chain too): for each count
of periods left, the mean and s.d. of the policy's action minus the rule's (clipped to the env's
bounds, as the anchored policy plays it at a zero correction), per action dimension, in env units.

    python benchmarks/correction_profile.py runs/anchor/NAME --moves --episodes 50

``--critic`` shows instead what the run's critic (its first member's, the lower of its twins)
believes, along the rule's own episodes: Q(s, u = -1) - Q(s, u = 0), the value it gives ordering
nothing instead of the rule's order, beside that difference's true value where it is known
exactly: with ``lead_time`` or fewer periods left the order never arrives, so ordering nothing
saves its purchase term, E[excess] * cost * order, in the learner's reward units. Also the u the
critic ranks best on a grid of 21 and the actor's own u.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

import aactool
from aactool.domains import resolve


def _checked(run: str, domain: str | None = "newsvendor"):
    """The run, where it is an anchored run (of ``domain``, unless None) with the calendar; else one
    line why not."""
    r = aactool.load_run(run)
    cfg = r.config
    if domain not in (None, cfg.domain) or cfg.anchor == "none":
        raise SystemExit(f"{run}: an anchored {domain or 'domain'} run is needed, got domain {cfg.domain}, anchor {cfg.anchor}")
    if not (cfg.env_kwargs or {}).get("observe_periods_left"):
        raise SystemExit(f"{run}: trained without observe_periods_left=true; the profile needs the calendar")
    return r


def _played(r, episodes: int, seed: int):
    """Each state of the run's best member's own fresh episodes: (obs, the rule's action there, the
    member's action, the env's action space), actions flat float64."""
    cfg = r.config
    dom = resolve(cfg.domain)
    rule = dom.heuristics[cfg.anchor]
    policy = r.policy(member="best")
    env = dom.make(**cfg.env_kwargs)
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done = False
        while not done:
            h = np.asarray(rule.policy(cfg.anchor_params, obs), np.float64).reshape(-1)
            a = np.asarray(policy.predict(obs), np.float64).reshape(-1)
            yield obs, h, a, env.action_space
            obs, _, terminated, truncated, _ = env.step(a.astype(np.float32))
            done = terminated or truncated


def profile(run: str, episodes: int, seed: int) -> dict[int, tuple[float, float, int]]:
    """periods left -> (mean, s.d., states) of policy order / rule order, where the rule orders > 1."""
    factors: dict[int, list[float]] = {}
    for obs, rule_action, action, _ in _played(_checked(run), episodes, seed):
        q, a = float(rule_action[0]), float(action[0])
        if q > 1.0:
            factors.setdefault(int(obs[-1]), []).append(a / q)
    return {left: (float(np.mean(v)), float(np.std(v)), len(v)) for left, v in sorted(factors.items())}


def moves(run: str, episodes: int, seed: int) -> dict[int, tuple[list[float], list[float], int]]:
    """periods left -> (mean, s.d., states) of policy action - rule action per action dimension,
    the rule's clipped to the env's bounds, both at the states the policy visits."""
    diffs: dict[int, list[np.ndarray]] = {}
    for obs, rule_action, action, space in _played(_checked(run, domain=None), episodes, seed):
        diffs.setdefault(int(obs[-1]), []).append(action - np.clip(rule_action, space.low, space.high))
    return {left: (np.mean(v, 0).tolist(), np.std(v, 0).tolist(), len(v)) for left, v in sorted(diffs.items())}


def critic_profile(run: str, episodes: int, seed: int) -> dict[int, dict[str, float]]:
    """periods left -> means over the rule's states of the critic's Q(u=-1) - Q(u=0), its true
    value (NaN where an order still arrives), the critic's best u and the actor's u."""
    import torch
    from scipy.stats import poisson

    from aactool.population import critic_layout, mlp_forward
    from aactool.rundir.reading import load_population

    r = _checked(run)
    cfg, pop = r.config, load_population(run)
    critic = torch.load(r.path / "final.pt", weights_only=False, map_location="cpu")["critic"][:1]
    q_layers = critic_layout(pop.obs_dim, pop.act_dim, pop.hidden).layers(critic)
    a_layers = pop.layout.layers(pop.actor[:1])
    env = pop.make_env()
    iface = env.interface.module()
    env.close()
    dom = resolve("newsvendor")
    norm = dom.reward_normalizer if cfg.reward_normalization == "episode" else (lambda obs: 1.0)
    game = dom.make(**cfg.env_kwargs)
    grid = torch.linspace(-1.0, 1.0, 21)
    rows: dict[int, list[tuple[float, float, float, float]]] = {}
    for ep in range(episodes):
        obs, _ = game.reset(seed=seed + ep)
        scale, done = pop.reward_scale / norm(np.asarray(obs, np.float64)), False
        while not done:
            raw = torch.as_tensor(obs, dtype=torch.float64).reshape(1, -1)
            state = torch.cat([torch.ones(1, 1), iface.features(raw)], 1)  # [k, *features], k = 1
            x = torch.cat([state.expand(len(grid), -1), grid.reshape(-1, 1)], 1).unsqueeze(0).expand(2, -1, -1)
            with torch.no_grad():
                q = mlp_forward(x.contiguous(), q_layers).squeeze(-1).min(0).values
                u = float(torch.tanh(mlp_forward(state.unsqueeze(0), a_layers)[0, 0, 0]))
            order = float(iface.proposal(raw)[0, 0])
            left, true = int(obs[-1]), float("nan")
            if left <= game.lead_time:
                on_hand, mu = float(obs[5]), float(obs[4])
                d = np.arange(int(on_hand) + 1)
                excess = float(np.sum((on_hand - d) * poisson.pmf(d, mu)))
                true = excess * float(obs[1]) * order * scale
            rows.setdefault(left, []).append((float(q[0] - q[10]), true, float(grid[int(q.argmax())]), u))
            obs, _, terminated, truncated, _ = game.step(np.array([order], np.float32))
            done = terminated or truncated
    names = ("critic", "true", "critic_best_u", "actor_u")
    return {left: dict(zip(names, np.mean(np.array(v), axis=0).tolist())) for left, v in sorted(rows.items())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2**31 + 5000, help="first episode seed (fresh: not a fitness seed)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the table")
    ap.add_argument("--critic", action="store_true", help="what the critic believes along the rule's episodes")
    ap.add_argument("--moves", action="store_true", help="any anchored domain: policy - rule per action, env units")
    args = ap.parse_args()
    if args.moves:
        got = moves(args.run, args.episodes, args.seed)
        if args.json:
            print(json.dumps({str(k): {"mean": m, "sd": s, "states": n} for k, (m, s, n) in got.items()}, indent=1))
            return
        print("periods left | policy - rule per action: mean (s.d.), states")
        for left, (m, s, n) in got.items():
            print(f"{left:12d} | " + "  ".join(f"{a:+.2f} ({b:.2f})" for a, b in zip(m, s)) + f"  {n}")
        return
    if args.critic:
        prof = critic_profile(args.run, args.episodes, args.seed)
        if args.json:
            print(json.dumps({str(k): v for k, v in prof.items()}, indent=1))
            return
        print("periods left | critic Q(u=-1) - Q(u=0) | its true value | critic's best u | actor's u")
        for left, v in prof.items():
            print(f"{left:12d} | {v['critic']:+.4f} | {v['true']:+.4f} | {v['critic_best_u']:+.2f} | {v['actor_u']:+.3f}")
        return
    prof = profile(args.run, args.episodes, args.seed)
    if args.json:
        print(json.dumps({str(k): {"mean": m, "sd": s, "states": n} for k, (m, s, n) in prof.items()}, indent=1))
        return
    print("periods left | policy / rule: mean (s.d., states)")
    for left, (m, s, n) in prof.items():
        print(f"{left:12d} | {m:.3f} ({s:.3f}, {n})")


if __name__ == "__main__":
    main()
