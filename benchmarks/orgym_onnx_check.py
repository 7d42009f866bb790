"""An exported policy (``aac ensemble --format onnx``) played in upstream or-gym 0.5.0, not our
port: onnxruntime maps each raw observation to the env action (an anchored run's ONNX carries its
heuristic, correction and scaling), held for the policy's k periods, on the episodes that
``aac eval --seed S`` plays (``np.random.seed(S + e)`` replays our env's episode ``S + e`` upstream).
It prints the mean return and, given the run's ``eval.json`` (``package.py run``'s), the difference
from that policy's recorded returns over the same seeds, episode by episode, and from its mean.

    python benchmarks/orgym_onnx_check.py benchmarks/results/anchor/NAME/policy.onnx --domain newsvendor \\
        --episodes 100 --eval benchmarks/results/anchor/NAME/eval.json [--policy ensemble]
"""
from __future__ import annotations

import argparse
import json
import math
import warnings

import numpy as np

from aactool.compare import FRESH_SEED


def upstream_env(domain: str):
    if not hasattr(np, "Inf"):
        np.Inf = np.inf  # or-gym 0.5.0 still uses it (numpy 2 removed the alias)
    with warnings.catch_warnings():  # gym 0.26's notices on import and on its float32 boxes
        warnings.simplefilter("ignore")
        from or_gym.envs.classic_or.newsvendor import NewsvendorEnv
        from or_gym.envs.supply_chain.inventory_management import InvManagementLostSalesEnv
        return {"newsvendor": NewsvendorEnv, "inventory": InvManagementLostSalesEnv}[domain]()


def play(onnx_path: str, domain: str, episodes: int, seed: int) -> tuple[list[float], int]:
    import onnxruntime as ort
    sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
    card = json.loads(sess.get_modelmeta().custom_metadata_map["model_card"])
    k = int(card["k_tuned"])
    # our port's observe_periods_left (not in or-gym): the periods left, appended as the last feature
    periods_left = domain == "inventory" and bool((card.get("env_kwargs") or {}).get("observe_periods_left"))
    returns = []
    state = np.random.get_state()
    try:
        for e in range(episodes):
            env = upstream_env(domain)  # InvManagement seeds the global RNG when built: seed after
            np.random.seed(seed + e)
            obs, total, done = env.reset(), 0.0, False
            while not done:
                x = np.append(obs, env.num_periods - env.period) if periods_left else obs
                a = sess.run(None, {"obs": np.asarray(x, np.float32)[None], "k": np.array([k], np.float32)})[0][0]
                for _ in range(k):
                    obs, r, done, _ = env.step(float(a[0]) if domain == "newsvendor" else a.copy())
                    total += float(r)
                    if done:
                        break
            returns.append(total)
    finally:
        np.random.set_state(state)
    return returns, k


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("onnx")
    ap.add_argument("--domain", required=True, choices=["newsvendor", "inventory"])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=FRESH_SEED)
    ap.add_argument("--eval", default=None, help="the run's eval.json, whose returns on the same seeds it is held against")
    ap.add_argument("--policy", default="ensemble", choices=["ensemble", "best"])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    returns, k = play(args.onnx, args.domain, args.episodes, args.seed)
    n = len(returns)
    mean = sum(returns) / n
    se = math.sqrt(sum((r - mean) ** 2 for r in returns) / (n - 1) / n)
    out = {"onnx": args.onnx, "domain": args.domain, "episodes": n, "seeds": [args.seed, args.seed + n - 1], "k": k,
           "mean": mean, "se": se, "returns": returns}
    if args.eval:
        ev = json.loads(open(args.eval).read())
        if ev.get("eval_seeds") != args.seed:
            raise SystemExit(f"{args.eval} was evaluated from seed {ev.get('eval_seeds')}, not {args.seed}")
        rec = ev[args.policy]["returns"][:n]
        diff = [a - b for a, b in zip(returns, rec)]
        out["eval_mean"] = ev[args.policy]["mean"]
        out["eval_mean_same_seeds"] = sum(rec) / n
        out["max_abs_episode_diff"] = max(abs(d) for d in diff)
        out["within_2se_of_eval_mean"] = abs(mean - ev[args.policy]["mean"]) <= 2 * se
    if args.json:
        print(json.dumps(out))
        return
    print(f"upstream or-gym, {n} episodes from seed {args.seed}, k {k}: mean {mean:.6g} ± {se:.3g} (s.e.)")
    if args.eval:
        print(f"eval.json {args.policy}: mean {out['eval_mean']:.6g} over {ev[args.policy]['episodes']} episodes, "
              f"{out['eval_mean_same_seeds']:.6g} over these {n}; largest episode difference "
              f"{out['max_abs_episode_diff']:.3g}; within 2 s.e. of eval.json's mean: {out['within_2se_of_eval_mean']}")


if __name__ == "__main__":
    main()
