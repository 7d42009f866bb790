"""Heuristic-anchored AAC end to end on Newsvendor (aac-orgym): the first epoch already scores
at the heuristic's level, the resume is bit-exact, the exported ONNX carries the whole policy
(heuristic + correction + scaling) into a venv with only onnxruntime, and the CLI's bad input."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

import aactool
from aactool import rundir as ckpt
from aactool.api import build_config, run_interface
from aactool.baseline import evaluate_heuristic
from aactool.domains import resolve
from aactool.errors import DomainError
from aactool.evaluation import evaluate, select
from aactool.export import build_policy, export_policy
from aactool.trainer import Trainer, write_config

try:
    resolve("newsvendor")
except DomainError:
    pytest.skip("aac-orgym is not installed", allow_module_level=True)

Z = -2.0
TINY = {
    "domain": "newsvendor", "population": 3, "total_steps": 3 * 40, "epoch_steps": 40, "warmup_steps": 120,
    "hidden": 32, "eval_episodes": 2, "batch_size": 32, "k_max": 3, "device": "cpu", "seed": 5,
    "search_space": {"c": {"max": 2}, "a": {"max": 2}},
    "anchor": "base-stock", "anchor_params": {"z": Z}, "obs_scaling": "bounds",
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("anchored")
    anchored = aactool.train({**TINY, "run_dir": str(root / "anchored")}).path
    plain = {k: v for k, v in TINY.items() if not k.startswith("anchor") and k != "obs_scaling"}
    return {"anchored": anchored, "plain": aactool.train({**plain, "run_dir": str(root / "plain")}).path}


def test_epoch_one_scores_the_heuristics_level(runs):
    heur = evaluate_heuristic(resolve("newsvendor"), "base-stock", {"z": Z}, episodes=40, seed=777)
    got = {name: evaluate(run, member="best", episodes=40, seed=777)["mean"] for name, run in runs.items()}
    # after one short epoch the anchored members are the heuristic plus a small correction; the
    # paper's AAC still orders from the uniform warm-up's neighbourhood (returns of about -1e8)
    assert abs(got["anchored"] - heur["mean"]) < 0.35 * abs(heur["mean"]), (got, heur["mean"])
    assert got["plain"] < heur["mean"] - 10 * abs(heur["mean"]), (got, heur["mean"])
    cfg = yaml_config(runs["anchored"])
    assert cfg["anchor"] == "base-stock" and cfg["anchor_params"] == {"z": Z}


def test_each_epoch_logs_the_heuristic_on_the_members_own_episodes(runs, tmp_path):
    # an actor learning rate of 1e-30 leaves every correction at its zero start, so on the epoch's
    # common episodes each member scores exactly what the heuristic alone scores there (on any
    # other episodes it would not)
    run = aactool.train({**TINY, "total_steps": 2 * 3 * 40, "actor_lr": 1e-30, "run_dir": str(tmp_path / "r")}).path
    rows = [json.loads(line) for line in (run / ckpt.METRICS).read_text().splitlines()]
    assert len(rows) == 2 and all("fitness/anchor" in r for r in rows)
    for r in rows:
        np.testing.assert_allclose(r["fitness"], r["fitness/anchor"], rtol=1e-6)
    assert len({r["fitness/anchor"] for r in rows}) == len(rows)  # fresh episodes each epoch
    plain = [json.loads(line) for line in (runs["plain"] / ckpt.METRICS).read_text().splitlines()]
    assert not any("fitness/anchor" in r for r in plain)


def yaml_config(run: Path) -> dict:
    return ckpt.read_config(run)


def test_a_zero_correction_is_exactly_the_heuristic(runs):
    pop = ckpt.load_population(runs["anchored"])
    w, b = pop.layout.layers(pop.actor)[-1]
    w[:, :, :1] = 0.0
    b[:, :, :1] = 0.0
    policy, card = build_policy(pop, select(pop, None, ensemble=True))
    env = pop.make_env()
    rng = np.random.default_rng(1)
    for seed in rng.integers(0, 10_000, size=5):
        env.reset(seed=int(seed))
        with torch.no_grad():
            got = policy(torch.as_tensor(env.raw_observation, dtype=torch.float32)).numpy()
        mu = float(env.raw_observation[4])
        np.testing.assert_allclose(got, [max(0.0, mu + Z * np.sqrt(mu))], rtol=1e-6)
    assert card["interface"]["anchor"] == "base-stock" and card["observation"]["dim"] == 10


def _trainer(run_dir: Path) -> Trainer:
    cfg, domain = build_config([{**TINY, "total_steps": 3 * 80}])
    run_dir.mkdir(parents=True, exist_ok=True)
    write_config(run_dir, cfg)
    ckpt.write_run_json(run_dir, domain=cfg.domain, status="running")
    return Trainer(cfg, domain, run_dir, interface=run_interface(cfg, domain))


def _metrics(run_dir: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run_dir / ckpt.METRICS).read_text().splitlines()]
    return [{k: v for k, v in r.items() if k not in ("wall_time", "epoch_seconds")} for r in rows]


def test_an_anchored_run_resumes_bit_for_bit(tmp_path):
    full = _trainer(tmp_path / "full")
    full.run()
    staged = _trainer(tmp_path / "staged")
    staged.run(stop_after_epoch=1)
    resumed = _trainer(tmp_path / "staged")
    resumed.run(resume=True)
    assert _metrics(tmp_path / "staged") == _metrics(tmp_path / "full")
    a, b = full.members.learner.state_dict(), resumed.members.learner.state_dict()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    n = full.members.buffer.size
    assert torch.equal(full.members.buffer.obs[:n], resumed.members.buffer.obs[:n])
    assert torch.equal(full.members.buffer.action[:n], resumed.members.buffer.action[:n])


_ORT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import onnxruntime as ort
    s = ort.InferenceSession("anchored.onnx", providers=["CPUExecutionProvider"])
    d = np.load("in.npz")
    np.save("out.npy", s.run(None, {"obs": d["obs"], "k": d["k"]})[0])
    print(json.dumps(sorted(sys.modules.keys() & {"torch", "aactool", "aac_orgym"})))
""")


def test_the_anchored_onnx_is_the_whole_policy_in_an_onnxruntime_only_venv(runs, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "onnxruntime", "numpy"],
                   check=True, timeout=600)
    export_policy(tmp_path / "anchored.onnx", run=runs["anchored"], member="ensemble")
    card = json.loads((tmp_path / "anchored.json").read_text())
    pop = ckpt.load_population(runs["anchored"])
    env = pop.make_env()
    obs = []
    for seed in range(40):  # raw observations the env produces, mid-episode ones included
        env.reset(seed=seed)
        for _ in range(seed % 4):
            env.step(np.zeros(1, np.float32))
        obs.append(env.raw_observation.astype(np.float32))
    obs = np.stack(obs)
    k = np.full(len(obs), float(card["k_tuned"]), np.float32)
    np.savez(tmp_path / "in.npz", obs=obs, k=k)
    (tmp_path / "run.py").write_text(_ORT)
    proc = subprocess.run([str(py), "run.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == []
    got = np.load(tmp_path / "out.npy")
    # the reference, in numpy: the env's own interface around the members' mean correction
    policy, _ = build_policy(pop, select(pop, None, ensemble=True))
    iface = env.interface
    for i in range(len(obs)):
        x = np.concatenate([[k[i]], iface.observe(obs[i].astype(np.float64))]).astype(np.float32)
        with torch.no_grad():
            u = policy._mean_action(torch.as_tensor(x)[None]).double().numpy()[0]
        np.testing.assert_allclose(got[i], iface.act(obs[i].astype(np.float64), u), rtol=1e-5, atol=1e-4)


def _aac(args, cwd):
    return subprocess.run([sys.executable, "-m", "aactool.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_cli_bad_anchor_input_is_one_line_and_writes_nothing(tmp_path):
    other = tmp_path / "inv.json"
    other.write_text(json.dumps({"domain": "inventory", "heuristic": "base-stock", "params": {"S1": 1, "S2": 2, "S3": 3}}))
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({"domain": "newsvendor", "heuristic": "base-stock", "params": {}}))
    for args, text in (
            (["--domain", "gym:Pendulum-v1", "--anchor", "base-stock"], "declares no heuristics"),
            (["--domain", "newsvendor", "--anchor", "base-stok"], "has no such heuristic"),
            (["--domain", "newsvendor", "--anchor", "base-stock", "--anchor-params", str(other)],
             "is for domain 'inventory', not 'newsvendor'"),
            (["--domain", "newsvendor", "--anchor", "base-stock", "--anchor-params", str(partial)], "missing z"),
            (["--domain", "newsvendor", "--anchor", "base-stock", "--set", "anchor_params.z=9"],
             "outside the heuristic's bounds"),
            (["--domain", "newsvendor", "--anchor", "none", "--anchor-params", str(partial)],
             "--anchor-params needs --anchor NAME"),
            (["--domain", "newsvendor", "--anchor-params", str(partial)], "missing z"),  # the file's heuristic
            (["--domain", "inventory", "--env-kwargs", "observe_periods_left=false"],
             "default anchor base-stock-horizon reads a feature"),
            (["--domain", "newsvendor", "--algo", "sac", "--anchor", "base-stock", "--anchor-params",
              str(tmp_path / "nope.json")], "no such file")):
        r = _aac(["train", *args, "--steps", "100"], tmp_path)
        assert r.returncode != 0, args
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
        assert any(text in ln for ln in lines), (args, r.stderr)
        assert len(lines) <= 2, r.stderr  # the error and its fix
        assert not (tmp_path / "runs").exists(), args


def test_the_anchored_onnx_plays_upstream_orgym_as_aac_eval_scores_it(runs, tmp_path):
    """benchmarks/orgym_onnx_check.py: the export in or-gym 0.5.0 itself (not our port) on the
    seeds `aac eval --seed S` plays gives the same returns, episode by episode."""
    pytest.importorskip("or_gym")
    export_policy(tmp_path / "p.onnx", run=runs["anchored"], member="ensemble")
    res = evaluate(runs["anchored"], ensemble=True, episodes=6, seed=2**31)
    (tmp_path / "eval.json").write_text(json.dumps({"eval_seeds": 2**31, "ensemble": {
        "returns": res["returns"], "mean": res["mean"], "episodes": 6}}))
    bench = Path(__file__).resolve().parents[2] / "benchmarks" / "orgym_onnx_check.py"
    r = subprocess.run([sys.executable, str(bench), str(tmp_path / "p.onnx"), "--domain", "newsvendor", "--episodes",
                        "6", "--eval", str(tmp_path / "eval.json"), "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    np.testing.assert_allclose(out["returns"], res["returns"], rtol=1e-6, atol=1.0)
    assert out["within_2se_of_eval_mean"] and out["max_abs_episode_diff"] < 1.0


def test_an_anchored_trajectory_holds_the_raw_states_the_env_gave(runs, tmp_path):
    import csv
    evaluate(runs["anchored"], member="best", episodes=2, seed=3, trajectory=tmp_path / "t.csv")
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    assert len(rows) >= 2 * 40 // TINY["k_max"]  # two 40-period episodes, each order held k <= k_max periods
    obs_cols = [c for c in rows[0] if c.startswith("obs_")]
    assert len(obs_cols) == 10 and "env_action_0" not in rows[0]  # newsvendor's own 5 + 5-period pipeline
    for r in rows:
        price, cost, mu = float(r["obs_0"]), float(r["obs_1"]), float(r["obs_4"])
        assert 1 <= price <= 100 and 1 <= cost <= price and 0 <= mu <= 200  # env units, not scaled to [-1, 1]


def test_final_pt_keeps_the_scale_it_trained_with_and_a_warm_start_must_match(runs, tmp_path):
    final = ckpt.load_state(runs["anchored"] / ckpt.FINAL, "final population")
    assert final["interface"]["scale"] == [10.0]  # resolved from the plugin when it trained
    assert "seconds" not in (ckpt.read_config(runs["anchored"]).get("anchor_source") or {})
    from aactool.errors import RunDirError
    from aactool.rundir import init_source
    with pytest.raises(RunDirError, match="trained on anchor base-stock"):
        init_source(runs["anchored"], 12, 1, 3, None)  # this run: raw observations, no anchor
    with pytest.raises(RunDirError, match="trained on the raw observation"):
        init_source(runs["plain"], 12, 1, 3, {"anchor": "base-stock", "params": {"z": Z}, "scale": None,
                                              "obs_scaling": "bounds"})
    src = init_source(runs["anchored"], 12, 1, 3, {"anchor": "base-stock", "params": {"z": Z}, "scale": None,
                                                    "obs_scaling": "bounds"})
    assert src["run"] == str(runs["anchored"])


def test_the_epoch_table_shows_the_heuristic_column_within_80_columns(monkeypatch):
    import io
    from rich.console import Console
    from aactool.cli import train as cli_train
    buf = io.StringIO()
    monkeypatch.setattr(cli_train, "console", Console(file=buf, width=80, color_system=None))
    rec = {"epoch": 12, "steps": 1_000_000, "raw_steps": 2_345_678, "fitness/best": 187_889.4,
           "fitness/median": 186_301.0, "fitness/anchor": 183_209.2, "best_member": 0,
           "hparams": [{"a": 12, "c": 38, "k": 5, "h": 0.34}], "gamma": [0.947], "epoch_seconds": 1176.2, "diverged": []}
    display = cli_train._Display(quiet=True)
    display.on_epoch(rec)
    display.on_epoch({k: v for k, v in rec.items() if k != "fitness/anchor"} | {"epoch": 13})
    lines = buf.getvalue().splitlines()
    assert lines[1].startswith("heuristic: the anchor alone")
    assert lines[2].split()[5] == "heuristic" and lines[3].split()[3:6] == ["1.88e+05", "1.86e+05", "1.83e+05"]
    assert all(len(line) <= 80 for line in lines), lines


# ----------------------------------------------------------------------------- never worse than its anchor
def test_the_run_ends_with_a_paired_validation_against_its_anchor(runs):
    from aactool.baseline import episode_returns
    from aactool.validation import FILE, VALIDATION_SEED, validate
    saved = json.loads((runs["anchored"] / FILE).read_text())  # written when aactool.train returned
    assert saved["episodes"] == 100 and saved["seeds"][0] == VALIDATION_SEED
    assert not (runs["plain"] / FILE).exists()  # nothing to guard without an anchor
    res = validate(runs["anchored"], episodes=12)
    seeds = VALIDATION_SEED + np.arange(12)
    dom = resolve("newsvendor")
    heur = episode_returns(dom, dom.heuristics["base-stock"], {"z": Z}, {}, seeds, clip=True)
    # the heuristic's own episodes (to float32 rounding: `aac baseline` hands the env the action
    # space's float32, the policies' wrapper float64, as an exported policy returns it)
    np.testing.assert_allclose(res["rows"]["anchor"]["returns"], heur, rtol=1e-6)
    best = evaluate(runs["anchored"], member="best", episodes=12, seed=VALIDATION_SEED)
    ens = evaluate(runs["anchored"], ensemble=True, episodes=12, seed=VALIDATION_SEED)
    np.testing.assert_allclose(res["rows"]["best"]["returns"], best["returns"])
    np.testing.assert_allclose(res["rows"]["ensemble"]["returns"], ens["returns"])
    for name, r in (("best", best), ("ensemble", ens)):
        d = np.subtract(r["returns"], res["rows"]["anchor"]["returns"])  # episode by episode
        assert res["rows"][name]["vs_anchor"]["mean"] == pytest.approx(d.mean())
        assert res["rows"][name]["vs_anchor"]["se"] == pytest.approx(d.std(ddof=1) / np.sqrt(12))


def _zero_correction_copy(run: Path, dest: Path) -> Path:
    """The run with every member's correction at zero: the learned policy IS the anchor."""
    import shutil
    from aactool.validation import FILE
    shutil.copytree(run, dest, symlinks=True)
    (dest / FILE).unlink()
    st = ckpt.load_state(dest / ckpt.FINAL, "final population")
    actor = st["actor"].clone()
    w, b = ckpt.load_population(dest).layout.layers(actor)[-1]
    w[:, :, :1] = 0.0
    b[:, :, :1] = 0.0
    torch.save({**st, "actor": actor}, dest / ckpt.FINAL)
    return dest


def _onnx_actions(path: Path, obs: np.ndarray, k: float) -> np.ndarray:
    import onnxruntime as ort
    s = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return s.run(None, {"obs": obs, "k": np.full(len(obs), k, np.float32)})[0]


def _raw_observations(pop, n: int = 12) -> np.ndarray:
    env = pop.make_env()
    out = []
    for seed in range(n):
        env.reset(seed=seed)
        for _ in range(seed % 3):
            env.step(np.zeros(1, np.float32))
        out.append(env.raw_observation.astype(np.float32))
    return np.stack(out)


def test_aac_ensemble_exports_the_anchor_when_the_learner_is_not_ahead(runs, tmp_path):
    pytest.importorskip("onnxruntime")
    run = _zero_correction_copy(runs["anchored"], tmp_path / "zero")
    r = _aac(["ensemble", str(run), "--out", str(tmp_path / "p.onnx"), "--validation-episodes", "20"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "not ahead of its anchor by 2 s.e." in r.stdout and "exporting anchor base-stock (z=-2) alone" in r.stdout
    assert "vs the anchor (paired, 20 episodes)" in r.stdout, r.stdout
    card = json.loads((tmp_path / "p.json").read_text())
    assert card["policy"] == "anchor" and card["chosen_by"]["policy"] == "anchor" and card["k_tuned"] == 1
    assert json.loads((run / "validation.json").read_text())["episodes"] == 20
    obs = _raw_observations(ckpt.load_population(run))
    mu = obs[:, 4].astype(np.float64)
    for k in (1.0, 3.0):  # the anchor's action whatever k the caller passes
        np.testing.assert_allclose(_onnx_actions(tmp_path / "p.onnx", obs, k)[:, 0],
                                   np.maximum(0.0, mu + Z * np.sqrt(mu)), rtol=1e-6)
    # the explicit choice overrides it
    r = _aac(["ensemble", str(run), "--out", str(tmp_path / "e.onnx"), "--member", "ensemble"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "e.json").read_text())["policy"] == "ensemble" and "validation" not in r.stdout


def test_member_anchor_exports_the_heuristic_not_the_learned_correction(runs, tmp_path):
    pytest.importorskip("onnxruntime")
    res = export_policy(tmp_path / "a.onnx", run=runs["anchored"], member="anchor")
    assert res["card"]["policy"] == "anchor" and res["card"]["members"] == [] and res["validation"] is None
    export_policy(tmp_path / "l.onnx", run=runs["anchored"], member="best")
    pop = ckpt.load_population(runs["anchored"])
    obs = _raw_observations(pop)
    mu = obs[:, 4].astype(np.float64)
    got = _onnx_actions(tmp_path / "a.onnx", obs, 3.0)
    np.testing.assert_allclose(got[:, 0], np.maximum(0.0, mu + Z * np.sqrt(mu)), rtol=1e-6)
    assert not np.allclose(_onnx_actions(tmp_path / "l.onnx", obs, 3.0), got)  # the trained one does correct
    onnx = pytest.importorskip("onnx")
    a, b = (onnx.load(str(tmp_path / f)) for f in ("a.onnx", "l.onnx"))
    assert [n.op_type for n in a.graph.node] == [n.op_type for n in b.graph.node]  # one member's graph
    assert [i.name for i in a.graph.input] == [i.name for i in b.graph.input] == ["obs", "k"]
    with pytest.raises(aactool.errors.UsageError, match="has no anchor"):
        export_policy(tmp_path / "x.onnx", run=runs["plain"], member="anchor")
    with pytest.raises(aactool.errors.UsageError, match="exports no ensemble"):
        export_policy(tmp_path / "x.onnx", run=runs["anchored"], member="anchor", top=2)


def test_aac_eval_shows_the_validation_table_computing_it_when_missing(runs, tmp_path):
    import shutil
    from aactool.validation import FILE
    run = tmp_path / "copy"
    shutil.copytree(runs["anchored"], run, symlinks=True)
    (run / FILE).unlink()
    r = _aac(["eval", str(run), "--episodes", "2", "--validation-episodes", "8"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "validation: 8 fresh episodes (seeds 3221225472..3221225479)" in r.stdout
    for label in ("best member (", "ensemble of 3", "anchor base-stock (z=-2) alone", "aac ensemble exports"):
        assert label in r.stdout, (label, r.stdout)
    assert json.loads((run / FILE).read_text())["episodes"] == 8
    # no tuned base-stock in the run: the share of the anchor -> optimum gap, for the eval's policy and each row
    assert "share of the anchor base-stock (z=-2) → optimum gap closed: best member (" in r.stdout, r.stdout
    val = json.loads((run / FILE).read_text())["gap"]
    rows = json.loads((run / FILE).read_text())["rows"]
    assert val["reference"] == "anchor base-stock (z=-2)" and set(val["shares"]) == {rows["best"]["label"],
                                                                                    rows["ensemble"]["label"]}
    opt = [resolve("newsvendor").oracle({}, s) for s in range(3221225472, 3221225480)]
    d = np.subtract(rows["ensemble"]["returns"], rows["anchor"]["returns"])
    assert val["shares"][rows["ensemble"]["label"]]["share"] == pytest.approx(
        d.mean() / np.subtract(opt, rows["anchor"]["returns"]).mean(), rel=1e-9)
    # a tuned base-stock saved into the run since: the shares are measured from it, the anchor alone's too
    (run / "baseline-base-stock.json").write_text(json.dumps({"domain": "newsvendor", "heuristic": "base-stock",
                                                              "params": {"z": -1.5}}))
    r = _aac(["eval", str(run), "--episodes", "2", "--validation-episodes", "8"], tmp_path)
    assert r.returncode == 0 and "share of the tuned base-stock (z=-1.5) → optimum gap closed: best member (" in r.stdout
    assert "anchor alone " in r.stdout.splitlines()[-2], r.stdout
    # --baseline FILE: the eval's line and the validation's both measure from it
    (tmp_path / "other.json").write_text(json.dumps({"domain": "newsvendor", "heuristic": "base-stock",
                                                     "params": {"z": -1.0}}))
    r = _aac(["eval", str(run), "--episodes", "2", "--baseline", str(tmp_path / "other.json")], tmp_path)
    assert r.returncode == 0 and r.stdout.count("share of the tuned base-stock (z=-1) → optimum gap closed") == 2
    (tmp_path / "bad.json").write_text(json.dumps({"domain": "inventory", "heuristic": "base-stock", "params": {}}))
    r = _aac(["eval", str(run), "--episodes", "2", "--baseline", str(tmp_path / "bad.json")], tmp_path)
    assert r.returncode == 2 and "is for domain 'inventory', not 'newsvendor'" in r.stderr, r.stderr
    r = _aac(["eval", str(runs["plain"]), "--episodes", "2", "--json"], tmp_path)
    assert r.returncode == 0 and "validation" not in json.loads(r.stdout)


# ----------------------------------------------------------------------------- the default anchor
def test_aac_train_anchors_newsvendor_on_its_default_rule_and_anchor_none_is_the_papers(tmp_path):
    from tiny_cli import tiny_train
    r = subprocess.run(tiny_train("newsvendor", "d", "--set", "anchor_params.z_shift=0", "--validation-episodes", "6"),
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "anchored on fractile, newsvendor's default rule" in r.stdout and "--anchor none trains the paper" in r.stdout
    cfg = ckpt.read_config(tmp_path / "d")
    assert cfg["anchor"] == "fractile" and cfg["anchor_params"] == {"z_shift": 0.0}
    assert "validation: 6 fresh episodes" in r.stdout and "anchor fractile (z_shift=0) alone" in r.stdout
    assert json.loads((tmp_path / "d" / "validation.json").read_text())["anchor"] == "fractile"
    r = subprocess.run(tiny_train("newsvendor", "p", "--anchor", "none"), cwd=tmp_path, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    cfg = ckpt.read_config(tmp_path / "p")
    assert cfg["anchor"] == "none" and not cfg["anchor_params"] and "anchored on" not in r.stdout
    assert not (tmp_path / "p" / "validation.json").exists() and "validation:" not in r.stdout
    assert ckpt.load_state(tmp_path / "p" / ckpt.FINAL, "final population").get("interface") is None


def test_the_default_anchor_layer(tmp_path):
    from aactool.anchor import default_layer
    from aactool.errors import ConfigError
    from aactool.cli.train import _default_anchor
    inv = resolve("inventory")
    layer, note = default_layer(inv, [{"domain": "inventory"}])
    assert layer == {"anchor": "base-stock-horizon", "env_kwargs": {"observe_periods_left": True}}
    assert "with --env-kwargs observe_periods_left=true, which the rule reads" in note
    # the layers' own choice wins: an anchor named anywhere, none included
    for given in ({"anchor": "none"}, {"anchor": "base-stock"}):
        assert default_layer(inv, [{"domain": "inventory"}, given]) == ({}, None)
    with pytest.raises(ConfigError, match="default anchor base-stock-horizon"):
        default_layer(inv, [{"domain": "inventory", "env_kwargs": {"observe_periods_left": False}}])
    assert default_layer(resolve("gym:Pendulum-v1"), [{"domain": "gym:Pendulum-v1"}]) == ({}, None)
    cfg, _ = build_config([layer, {"domain": "inventory", "anchor_params": {
        **{f"S{i}": 100.0 for i in (1, 2, 3)}, **{f"H{i}": 2.0 for i in (1, 2, 3)}}}])
    assert cfg.anchor == "base-stock-horizon" and cfg.env_kwargs == {"observe_periods_left": True}
    # --anchor-params FILE without --anchor: the file's own heuristic (here base-stock, not the default)
    f = tmp_path / "b.json"
    f.write_text(json.dumps({"domain": "newsvendor", "heuristic": "base-stock", "params": {"z": -1.0}}))
    flags = {"domain": "newsvendor"}
    layers, flags = _default_anchor([flags], flags, f)
    assert layers[-1]["anchor"] == flags["anchor"] == "base-stock"
