"""`aac eval`, `aac sweep-k`, `aac ensemble` on a tiny trained run, through the CLI entry point
with no RUN argument (runs/latest), plus the exported policy loaded without aactool."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

import aactool
from aactool.cli import main
from aactool.domains import resolve
from aactool.errors import DomainError
from aactool.rundir import load_population
from aactool.evaluation import Group, evaluate_groups, group_policy, select
from aactool.export import build_policy


def _domain() -> str:
    try:
        resolve("newsvendor")
        return "newsvendor"
    except DomainError:
        return "gym:Pendulum-v1"


TINY = {
    "population": 3, "total_steps": 600, "epoch_steps": 100, "warmup_steps": 200, "hidden": 32,
    "eval_episodes": 1, "batch_size": 32, "search_space": {"c": {"max": 1}, "a": {"max": 1}},
    "device": "cpu", "seed": 3,
}
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """A directory whose runs/latest is a finished tiny run."""
    root = tmp_path_factory.mktemp("readers")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # hidden-32 matmuls: extra intra-op threads only cost sync (40x on a busy box)
    try:
        aactool.train({**TINY, "domain": _domain(), "runs_root": str(root / "runs")})
    finally:
        torch.set_num_threads(threads)
    assert (root / "runs" / "latest" / "final.pt").exists()
    return root


def aac(args: list[str], capsys) -> tuple[int, str, str]:
    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


def test_eval_ensemble_at_k3(root, monkeypatch, capsys):
    monkeypatch.chdir(root)
    code, out, err = aac(["eval", "--ensemble", "--k", "3", "--episodes", "2"], capsys)
    assert code == 0, err
    assert "ensemble of 3" in out and "mean" in out and "IQM" in out
    assert "returns in env units over seeds 12345..12346" in out
    assert err == ""  # k=3 <= k_max: no warning
    code, out, err = aac(["eval", "--ensemble", "--k", "3", "--episodes", "2", "--json"], capsys)
    res = json.loads(out)
    assert res["policy"] == "ensemble" and res["members"] == [0, 1, 2] and res["k"] == 3
    assert res["observed_k"] == 3 and not res["misleading"] and len(res["returns"]) == 2
    assert res["min"] <= res["iqm"] <= res["max"] and res["std"] >= 0
    assert res["mean"] == pytest.approx(np.mean(res["returns"]))


def test_eval_member_default_k_misleading_and_top(root, monkeypatch, capsys):
    monkeypatch.chdir(root)
    pop = load_population(root / "runs" / "latest")
    code, out, _ = aac(["eval", "--json", "--episodes", "1"], capsys)
    res = json.loads(out)
    assert code == 0 and res["members"] == [pop.best] and res["k"] == int(pop.hparams[pop.best]["k"])
    code, out, _ = aac(["eval", "--member", "1", "--k", "2", "--misleading-k", "1", "--episodes", "1", "--json"],
                       capsys)
    res = json.loads(out)
    assert res["members"] == [1] and res["k"] == 2 and res["observed_k"] == 1 and res["misleading"]
    code, out, _ = aac(["eval", "--ensemble", "--top", "2", "--episodes", "1", "--misleading-k", "1"], capsys)
    assert code == 0 and "ensemble of top 2" in out and "misleading k" in out


def test_eval_beyond_k_max_warns_once(root, monkeypatch, capsys):
    monkeypatch.chdir(root)
    pop = load_population(root / "runs" / "latest")
    code, out, err = aac(["eval", "--k", str(pop.k_max + 2), "--episodes", "1"], capsys)
    assert code == 0
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and f"extrapolates beyond its training range (k_max={pop.k_max})" in lines[0]


def test_eval_plots(root, monkeypatch, capsys):
    monkeypatch.chdir(root)
    code, out, err = aac(["eval", "--plots", "--episodes", "1"], capsys)
    assert code == 0, err
    plots = root / "runs" / "latest" / "plots"
    for name in ("fitness.png", "best_hparams.png", "population_hparams.png"):
        assert (plots / name).read_bytes()[:8] == PNG
        assert f"wrote {(plots / name).resolve()}" in out or name in out


def test_sweep_k(root, monkeypatch, capsys):
    monkeypatch.chdir(root)
    run = (root / "runs" / "latest").resolve()
    pop = load_population(run)
    code, out, err = aac(["sweep-k", "--episodes", "2"], capsys)
    assert code == 0, err
    assert "sweep-k" in out and "shown 1" in out and "sweep-k.png" in out
    assert (run / "sweep-k.png").read_bytes()[:8] == PNG
    res = json.loads((run / "sweep-k.json").read_text())
    assert res["k_range"] == list(range(1, pop.k_max + 1))
    names = [p["name"] for p in res["policies"]]
    assert names == ["best", "ensemble"]
    for p in res["policies"]:
        assert len(p["results"]) == 2 * pop.k_max
        by = {(r["k"], r["misleading"]): r for r in p["results"]}
        assert by[(1, True)]["mean"] == by[(1, False)]["mean"]  # misleading at k=1 is no change
        assert all(by[(k, True)]["observed_k"] == 1 for k in res["k_range"])
    # every member too, and a custom k range beyond k_max (one warning line)
    code, out, err = aac(["sweep-k", "--members", "--k-range", f"1,{pop.k_max + 1}", "--episodes", "1", "--json"],
                         capsys)
    res = json.loads(out)
    assert [p["name"] for p in res["policies"]] == ["best", "ensemble", "member 0", "member 1", "member 2"]
    assert res["k_range"] == [1, pop.k_max + 1]
    assert len([line for line in err.splitlines() if line.strip()]) == 1 and "extrapolates" in err


def test_sweep_groups_match_single_evaluations(root):
    """The batched routing gives each group exactly the actions that evaluating it alone gives.

    Compared on actions, not returns: a member's GEMM over more stacked rows may block
    differently (1e-7 on AMD Zen 4), and newsvendor's 40-period returns amplify that to
    percents, while a routing error (a wrong member or weight) changes actions at O(1)."""
    from aactool.evaluation import group_policy
    pop = load_population(root / "runs" / "latest")
    groups = [(0,), (0, 1, 2), (2,)]
    one = np.random.default_rng(0).normal(size=(1, 4, pop.obs_dim)).astype(np.float32) * 50
    one[..., 0] = 1.0  # the k feature
    obs = np.repeat(one, len(groups), axis=0)  # every group sees the same states
    together = group_policy(pop, groups)(obs)
    for g, members in enumerate(groups):
        alone = group_policy(pop, [members])(obs[g:g + 1])[0]
        np.testing.assert_allclose(together[g], alone, atol=1e-5)
    # and the routing is not trivially equal: on the same states, members 0 and 2 act differently
    assert not np.allclose(together[0], together[2], atol=1e-3)
    # the batched evaluation runs every group with the same seeds (common random numbers)
    res = evaluate_groups(pop, [Group(m, 1, None) for m in groups], episodes=2, seed=5)
    assert res.shape == (3, 2) and np.isfinite(res).all()


def test_ensemble_export_loads_without_aactool(root, monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(root)
    code, out, err = aac(["ensemble", "--out", "policy.pt"], capsys)
    assert code == 0, err
    assert "policy.pt" in out and "policy.json" in out
    card = json.loads((root / "policy.json").read_text())
    pop = load_population(root / "runs" / "latest")
    assert card["domain"] == pop.domain_name and card["members"] == [0, 1, 2]
    assert card["k_tuned"] == int(pop.hparams[pop.best]["k"]) and card["aactool_version"] == aactool.__version__
    assert card["observation"]["dim"] == pop.obs_dim - 1 and card["action"]["dim"] == pop.act_dim
    assert {"gamma", "target_entropy", "a", "c", "k", "h", "g"} <= set(card["hparams"][0])
    # in-process ensemble (eager module) and the eval path's routed ensemble agree
    policy, _ = build_policy(pop, select(pop, None, ensemble=True))
    raw = pop.obs_dim - 1
    obs = torch.rand(6, raw, dtype=torch.float32) * 4
    ks = [1, 3, pop.k_max + 2]
    with torch.no_grad():
        want = torch.stack([policy(obs, k) for k in ks])
        x = torch.cat([torch.full((6, 1), 3.0), obs], 1).unsqueeze(0).numpy()
        routed = group_policy(pop, [[0, 1, 2]])(x)[0]
    np.testing.assert_allclose(policy.normalized_action(obs, 3).numpy(), routed, atol=1e-5)
    torch.save({"obs": obs, "ks": ks}, tmp_path / "inputs.pt")
    site = os.path.dirname(os.path.dirname(torch.__file__))
    script = textwrap.dedent(f"""
        import sys
        sys.path.append({site!r})
        try:
            import aactool
        except ImportError:
            pass
        else:
            raise SystemExit("aactool is importable here; the test would prove nothing")
        import torch
        inp = torch.load({str(tmp_path / 'inputs.pt')!r})
        policy = torch.jit.load({str(root / 'policy.pt')!r})
        out = [policy(inp["obs"], k) for k in inp["ks"]]
        out.append(policy(inp["obs"][0]))           # 1-D obs, default (tuned) k
        out.append(policy(inp["obs"], torch.tensor([1, 2, 3, 1, 2, 3])))  # per-row k
        torch.save(out, {str(tmp_path / 'out.pt')!r})
    """)
    proc = subprocess.run([sys.executable, "-I", "-S", "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = torch.load(tmp_path / "out.pt")
    for g, w in zip(got[:3], want):
        torch.testing.assert_close(g, w, atol=1e-6, rtol=0)
    torch.testing.assert_close(got[3], policy(obs[0], card["k_tuned"]), atol=1e-6, rtol=0)
    torch.testing.assert_close(got[4], policy(obs, torch.tensor([1, 2, 3, 1, 2, 3])), atol=1e-6, rtol=0)
    # --member / --top variants
    code, out, err = aac(["ensemble", "--member", "2", "-o", str(tmp_path / "m2.pt")], capsys)
    assert code == 0 and json.loads((tmp_path / "m2.json").read_text())["members"] == [2]
    code, out, err = aac(["ensemble", "--top", "2", "-o", str(tmp_path / "t2.pt")], capsys)
    assert code == 0 and len(json.loads((tmp_path / "t2.json").read_text())["members"]) == 2


def _bad_runs(root: Path, tmp: Path) -> dict[str, Path]:
    incomplete = tmp / "incomplete" / "runs" / "r1"
    incomplete.mkdir(parents=True)
    src = (root / "runs" / "latest").resolve()
    for name in ("run.json", "config.yaml"):
        shutil.copy(src / name, incomplete / name)
    os.symlink("r1", incomplete.parent / "latest")
    newer = tmp / "newer" / "runs" / "r1"
    newer.mkdir(parents=True)
    for name in ("run.json", "config.yaml", "final.pt"):
        shutil.copy(src / name, newer / name)
    info = json.loads((newer / "run.json").read_text())
    (newer / "run.json").write_text(json.dumps({**info, "format_version": 99}))
    os.symlink("r1", newer.parent / "latest")
    (tmp / "empty").mkdir()
    return {"empty": tmp / "empty", "incomplete": tmp / "incomplete", "newer": tmp / "newer"}


@pytest.mark.parametrize("where,args,msg", [
    ("empty", ["eval"], "no runs yet"),
    ("empty", ["sweep-k"], "no runs yet"),
    ("empty", ["ensemble"], "no runs yet"),
    ("incomplete", ["eval"], "incomplete: no final.pt"),
    ("incomplete", ["sweep-k"], "incomplete: no final.pt"),
    ("newer", ["eval"], "newer than"),
    ("root", ["eval", "--k", "0"], "--k must be >= 1"),
    ("root", ["eval", "--misleading-k", "0"], "--misleading-k must be >= 1"),
    ("root", ["eval", "--episodes", "0"], "--episodes must be >= 1"),
    ("root", ["sweep-k", "--seed", "-3"], "--seed must be a non-negative integer"),
    ("root", ["eval", "--member", "7"], "member 7 does not exist"),
    ("root", ["eval", "--member", "seven"], "--member must be 'best' or a member index"),
    ("root", ["eval", "--ensemble", "--top", "4"], "--top 4 is larger than the population (3 members)"),
    ("root", ["eval", "--top", "2"], "needs --ensemble"),
    ("root", ["eval", "--ensemble", "--member", "1"], "exclude each other"),
    ("root", ["sweep-k", "--top", "9"], "larger than the population"),
    ("root", ["sweep-k", "--k-range", "5-1"], "--k-range"),
    ("root", ["ensemble", "--top", "9"], "larger than the population"),
    ("root", ["ensemble", "--member", "5"], "member 5 does not exist"),
    ("root", ["ensemble", "--member", "1", "--top", "2"], "exclude each other"),
    ("root", ["ensemble", "--out", "card.json"], "ends in .json"),
    ("root", ["report", "--no-eval", "--out", "runs"], "--out 'runs' is a directory"),
    ("root", ["report", "--no-eval", "--out", "nosuch/r.html"], "the directory of --out 'nosuch/r.html' does not exist"),
    ("root", ["eval", "--episodes", "1", "--trajectory", "runs"], "--trajectory 'runs' is a directory"),
])
def test_errors_exit_2_with_one_line(root, tmp_path, monkeypatch, capsys, where, args, msg):
    dirs = _bad_runs(root, tmp_path) if where != "root" else {}
    monkeypatch.chdir(dirs.get(where, root))
    code, out, err = aac(args, capsys)
    assert code == 2, (out, err)
    assert len(err.strip().splitlines()) == 1 and msg in err and "Traceback" not in err + out


def test_without_matplotlib(root, monkeypatch, capsys):
    """--plots fails with one clear line; sweep-k still writes its JSON and says it skipped the PNG."""
    monkeypatch.chdir(root)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    code, out, err = aac(["eval", "--plots"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "matplotlib" in err
    run = (root / "runs" / "latest").resolve()
    (run / "sweep-k.json").unlink(missing_ok=True)
    code, out, err = aac(["sweep-k", "--episodes", "1", "--k-range", "1"], capsys)
    assert code == 0 and (run / "sweep-k.json").exists()
    assert len(err.strip().splitlines()) == 1 and "skipped sweep-k.png" in err


def test_eval_trajectory_csv_has_every_decision_and_matches_the_returns(root, monkeypatch, capsys, tmp_path):
    import csv
    monkeypatch.chdir(root)
    out = tmp_path / "traj.csv"
    code, stdout, err = aac(["eval", "--episodes", "2", "--trajectory", str(out), "--json"], capsys)
    assert code == 0, err
    res = json.loads(stdout)
    rows = list(csv.DictReader(out.open()))
    assert {"episode", "t", "k", "obs_0", "action_0", "reward"} <= set(rows[0])
    for e in (0, 1):  # the per-decision rewards add up to the episode's return
        ep = [r for r in rows if r["episode"] == str(e)]
        assert [int(r["t"]) for r in ep] == list(range(len(ep)))
        assert sum(float(r["reward"]) for r in ep) == pytest.approx(res["returns"][e], rel=1e-9, abs=1e-6)
    if res["domain"] == "newsvendor":  # the OR user's view: orders and demand per period
        assert "order_quantity" in rows[0] and "demand" in rows[0]
