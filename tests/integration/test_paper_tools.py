"""The tooling behind the committed results tables, on a finished (tiny) run:
``benchmarks/package.py`` (run, add-returns, recover, check) -> ``benchmarks/tables.py`` (paper,
log, ablations, anchor), and the run readers ``training_spread.py``, ``search_edges.py`` and
``correction_profile.py``."""
from __future__ import annotations

import importlib
import json
import math
import os
import shutil
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent.parent
BENCH = ROOT / "benchmarks"


def bench(name: str):
    """A benchmarks/ script imported as a module (benchmarks/ is not a package)."""
    sys.path.insert(0, str(BENCH))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(BENCH))

@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A tiny finished newsvendor AAC run under the name of the headline run, packaged by
    ``package.py run --onnx`` (a headline row's packaging) with this environment's `aac`."""
    aac = shutil.which("aac") or str(Path(sys.executable).parent / "aac")
    if not Path(aac).exists():
        pytest.skip("no `aac` on PATH")
    if subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True).returncode:
        pytest.skip("not a git checkout (package.py records the commit)")
    pytest.importorskip("aac_orgym")
    import aactool

    tmp = tmp_path_factory.mktemp("paper")
    runs, out = tmp / "runs", tmp / "results"
    name = "newsvendor-aac-500k"
    aactool.train({"domain": "newsvendor", "population": 2, "total_steps": 2 * 40, "epoch_steps": 20,
                   "warmup_steps": 40, "hidden": 16, "batch_size": 8, "eval_episodes": 1, "k_max": 2,
                   "device": "cpu", "run_dir": str(runs / name), "runs_root": str(runs)})  # not ./runs/latest
    r = subprocess.run([sys.executable, str(BENCH / "package.py"), "run", name, "--runs", str(runs), "--out", str(out),
                        "--episodes", "3", "--sweep-episodes", "2", "--onnx", "--aac", aac], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return runs, out, name, aac


def test_package_run_exports_the_onnx_only_with_onnx(tmp_path, monkeypatch):
    """A row is packaged without policy.onnx unless --onnx says it is a headline row; its eval.json
    names the `aac ensemble` command that makes the file from the run either way."""
    package = bench("package")
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"status": "finished", "domain": "newsvendor", "algo": "sac"}))
    (run / "config.yaml").write_text("seed: 0\n")
    (run / "metrics.jsonl").write_text(json.dumps({"epoch": 1, "steps": 10}) + "\n")
    calls = []
    res = {"mean": 1.0, "std": 0.0, "max": 1.0, "episodes": 1, "k": 1, "returns": [1.0]}
    monkeypatch.setattr(package, "run_aac", lambda aac, *args: calls.append(args[0]) or "")
    monkeypatch.setattr(package, "run_json", lambda aac, *args: res)
    monkeypatch.setattr(package, "commit", lambda: "0" * 40)
    for onnx in (False, True):
        calls.clear()
        package.package(tmp_path / "runs", "r", tmp_path / f"out-{onnx}", aac=Path("aac"), onnx=onnx)
        ev = json.loads((tmp_path / f"out-{onnx}" / "r" / "eval.json").read_text())
        assert ("ensemble" in calls) is onnx and "report" in calls
        assert ev["commands"]["export"].startswith(f"aac ensemble {run}") and ev["commands"]["export"].endswith(
            "r/policy.onnx")
    r = subprocess.run([sys.executable, str(BENCH / "package.py"), "run", "r", "--onnx", "--eval-only"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "give one of them" in r.stderr


def test_package_run_keeps_an_anchored_runs_validation_under_its_name(tmp_path, monkeypatch):
    """An anchored run's paired validation table (what `aac ensemble` chose from) goes into the
    package, named by the run's name in place of the run's machine path; a run without one has none."""
    package = bench("package")
    monkeypatch.setattr(package, "run_aac", lambda aac, *args: "")
    monkeypatch.setattr(package, "run_json", lambda aac, *args: {"mean": 1.0, "std": 0.0, "max": 1.0, "episodes": 1,
                                                                 "k": 1, "returns": [1.0]})
    monkeypatch.setattr(package, "commit", lambda: "0" * 40)
    for name, anchored in (("a", True), ("b", False)):
        run = tmp_path / "runs" / name
        run.mkdir(parents=True)
        (run / "run.json").write_text(json.dumps({"status": "finished", "domain": "newsvendor", "algo": "sac"}))
        (run / "config.yaml").write_text("seed: 0\n")
        (run / "metrics.jsonl").write_text(json.dumps({"epoch": 1, "steps": 10}) + "\n")
        if anchored:
            (run / "validation.json").write_text(json.dumps({"run": str(run.resolve()), "rows": {"best": {"mean": 2}}}))
        package.package(tmp_path / "runs", name, tmp_path / "out", aac=Path("aac"), eval_only=True)
    val = json.loads((tmp_path / "out" / "a" / "validation.json").read_text())
    assert val == {"run": "a", "rows": {"best": {"mean": 2}}}
    assert not (tmp_path / "out" / "b" / "validation.json").exists()


def test_package_run_packages_a_finished_run(finished_run):
    runs, out, name, aac = finished_run
    res = out / name
    assert {p.name for p in res.iterdir()} >= {"config.yaml", "metrics.jsonl", "eval.json", "policy.onnx",
                                               "policy.json", "report.html", "sweep-k.json", "sweep-k.png"}
    assert not list(res.glob("*.pt"))  # never a checkpoint
    ev = json.loads((res / "eval.json").read_text())
    last = json.loads((runs / name / "metrics.jsonl").read_text().splitlines()[-1])
    assert ev["domain"] == "newsvendor" and ev["algo"] == "aac" and ev["steps"] == last["steps"] and ev["seed"] == 0
    assert ev["best"]["episodes"] == 3 and ev["ensemble"]["episodes"] == 3
    assert sum(ev["ensemble"]["returns"]) / 3 == pytest.approx(ev["ensemble"]["mean"])  # kept for paired comparisons
    assert ev["eval_seeds"] == 2**31 and len(ev["commit"]) == 40
    sweep = json.loads((res / "sweep-k.json").read_text())
    assert sweep["k_range"] == list(range(1, 11)) and sweep["seeds"][0] == 2**31
    assert sweep["run"] == name  # the run's name, no machine path (the run's own sweep-k.json has its path)
    assert json.loads((runs / name / "sweep-k.json").read_text())["run"].endswith(f"/{name}")  # the path, there
    # every number can be made again with the command beside it
    cmd = ev["commands"]["ensemble"].split()
    assert cmd[0] == "aac"
    again = subprocess.run([aac, *cmd[1:], "--json"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["mean"] == pytest.approx(ev["ensemble"]["mean"])


def test_tables_paper_and_log_read_the_packaged_run(finished_run, tmp_path):
    runs, out, name, aac = finished_run
    tables = bench("tables")
    readme = (ROOT / "docs" / "results" / "paper.md").read_text()
    new, changed = tables.fill_paper(readme, out, runs)
    ev = json.loads((out / name / "eval.json").read_text())
    row = next(c for c in changed if c.startswith("Newsvendor AAC"))
    ens = ev["ensemble"]
    assert f"ensemble {tables._num(ens['mean'], 1e-4)} ± {tables._num(ens['std'], 1e-4)}" in row
    precision = yaml.safe_load((out / name / "config.yaml").read_text())["precision"]
    assert f"(3 episodes, k {ens['k']}, {precision})" in row
    one = tmp_path / "one" / "ib70-sac-100k"  # a 1-member run: one figure, not ensemble and member
    one.mkdir(parents=True)
    member = {"mean": -186_812.0, "std": 512.0, "max": -185_300.0, "episodes": 100, "k": 1}
    (one / "eval.json").write_text(json.dumps({"best": member, "ensemble": member}))
    (one / "config.yaml").write_text("population: 1\nprecision: fp32\n")
    assert tables.cell(one.name, 1e-3, one.parent, tmp_path) == "-186.8 ± 0.51, max -185.3 (100 episodes, k 1, fp32)"
    assert all("not trained here" in c for c in changed if c != row)  # the others have not run here

    log = (ROOT / "benchmarks" / "results" / "paper" / "README.md").read_text()
    new, done = tables.fill_log(log, runs, out, most=60)
    assert set(done) == set(tables.SCALE)
    line = next(ln for ln in new.split("\n") if ln.startswith(f"| {name} |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2] == f"finished; results in [`{name}/`]({name}/) (notes 1, 2)"  # the row's notes kept
    assert cells[3] == "2 of 2"
    metrics = [json.loads(x) for x in (runs / name / "metrics.jsonl").read_text().splitlines()]
    assert cells[4] == "1-2: " + ", ".join(f"{m['fitness/best'] * 1e-4:+.2f}" for m in metrics) + " (×1e-4)"
    assert cells[5].endswith(f"; {metrics[-1]['wall_time'] / 3600:.1f} h in all")
    assert cells[6].endswith(" UTC")


def test_tables_log_in_a_fresh_clone_reads_packaged_runs_from_their_results(finished_run, tmp_path):
    """runs/paper is gone: a packaged run's row is rebuilt from its committed metrics (its end
    time as written), and a run that was training is queued again rather than "running"."""
    runs, out, name, aac = finished_run
    tables = bench("tables")
    log = (ROOT / "benchmarks" / "results" / "paper" / "README.md").read_text()
    there, _ = tables.fill_log(log, runs, out, most=60)
    row = [ln for ln in there.split("\n") if ln.startswith(f"| {name} |")][0]
    other = "inventory-sac-500k"
    lines = [ln if not ln.startswith(f"| {other} |") else f"| {other} | 500,000 | running (abc1234) | 3 of 1000 | x | y | z |"
             for ln in there.split("\n")]
    gone, _ = tables.fill_log("\n".join(lines), tmp_path / "fresh-clone", out, most=60)
    assert [ln for ln in gone.split("\n") if ln.startswith(f"| {name} |")] == [row]
    assert f"| {other} | 500,000 | queued (abc1234) | – | – | – | – |" in gone.split("\n")


def test_package_recover_rebuilds_the_population_from_the_export_exactly(finished_run, tmp_path):
    """The packaging was cut off after the export and the run directory is gone: the population
    rebuilt from policy.onnx evaluates and sweeps to the very returns the trained one gave."""
    runs, out, name, aac = finished_run
    results, new_runs = tmp_path / "results", tmp_path / "runs"
    shutil.copytree(out / name, results / name)
    (results / name / "eval.json").unlink()
    (results / name / "report.html").unlink()
    os.utime(results / name / "metrics.jsonl", (0, 0))  # as a fresh checkout dates it: not the run's end
    recover = [sys.executable, str(BENCH / "package.py"), "recover", name, "--results", str(results)]
    r = subprocess.run(recover[:4] + ["--results", "results", "--runs", "runs"], cwd=tmp_path,  # as typed: relative
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert not (new_runs / name / "checkpoint.pt").exists() and (new_runs / name / "final.pt").exists()
    card = json.loads((results / name / "policy.json").read_text())
    created = datetime.strptime(card["created"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
    # the run's end for `tables.py log`: the export's time, not the copied file's (a checkout's)
    assert (new_runs / name / "metrics.jsonl").stat().st_mtime == created
    r = subprocess.run([sys.executable, str(BENCH / "package.py"), "run", name, "--runs", str(new_runs), "--out",
                        str(results), "--episodes", "3", "--sweep-episodes", "2", "--aac", aac], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    before, after = (json.loads((d / name / "eval.json").read_text()) for d in (out, results))
    assert after["recovered_from"].endswith(f"{name}/policy.onnx")
    for what in ("best", "ensemble"):
        assert after[what] == before[what]  # same members, same k, same fresh seeds: the same returns
    check = [sys.executable, str(BENCH / "package.py"), "check", name, "--results", str(results), "--before"]
    check += [str(new_runs / name / "sweep-k.before.json")]
    r = subprocess.run(check, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "agree exactly" in r.stdout, r.stdout + r.stderr  # same machine: bit for bit
    # a wrong recovery is caught: one changed return in the kept sweep
    sweep = json.loads((new_runs / name / "sweep-k.before.json").read_text())
    sweep["policies"][0]["results"][0]["mean"] = sweep["policies"][0]["results"][0]["mean"] * 1.01 + 1.0
    (tmp_path / "bad.json").write_text(json.dumps(sweep))
    r = subprocess.run(check[:-1] + [str(tmp_path / "bad.json")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "sweeps differ" in r.stderr
    # packaged now: a second recovery refuses
    r = subprocess.run(recover + ["--runs", str(tmp_path / "elsewhere")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "packaged already" in r.stderr


def test_package_adds_returns_to_an_old_package_from_its_export_when_the_run_is_gone(finished_run, tmp_path):
    runs, out, name, aac = finished_run
    results = tmp_path / "results"
    shutil.copytree(out / name, results / name)
    ev = json.loads((results / name / "eval.json").read_text())
    kept = {p: ev[p].pop("returns") for p in ("best", "ensemble")}  # as packaged before it kept them
    (results / name / "eval.json").write_text(json.dumps(ev))
    add = [sys.executable, str(BENCH / "package.py"), "add-returns", name, "--out", str(results), "--aac", aac]
    r = subprocess.run(add + ["--runs", str(tmp_path / "fresh-clone")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "returns added for best, ensemble" in r.stdout, r.stderr
    back = json.loads((results / name / "eval.json").read_text())
    assert {p: back[p]["returns"] for p in kept} == kept  # the rebuilt population: the very same episodes
    assert "policy.onnx" in back["returns_from"]["source"] and back["returns_from"]["mean_rel_diff"] == 0.0
    assert not (tmp_path / "fresh-clone").exists()  # rebuilt in a scratch folder, not in the runs root
    r = subprocess.run(add + ["--runs", str(runs)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "has its returns already" in r.stdout, r.stderr


def test_package_eval_only_and_tables_ablations_read_it_in_a_fresh_clone(finished_run, tmp_path):
    runs, out, name, aac = finished_run
    table = [sys.executable, str(BENCH / "tables.py"), "ablations", "--results", str(tmp_path / "abl")]
    pkg = [sys.executable, str(BENCH / "package.py"), "run", name, "--eval-only", "--aac", aac, "--out", str(tmp_path / "abl")]
    r = subprocess.run(pkg + ["--runs", str(runs), "--episodes", "3"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ev = json.loads((tmp_path / "abl" / name / "eval.json").read_text())
    assert ev["best"]["episodes"] == 3 and ev["eval_seeds"] == 2**31 and len(ev["commit"]) == 40
    assert not (tmp_path / "abl" / name / "policy.onnx").exists()  # --eval-only: no export
    again = subprocess.run([aac, *ev["commands"]["best"].split()[1:], "--json"], capture_output=True, text=True,
                           cwd=ROOT, timeout=120)
    assert again.returncode == 0 and json.loads(again.stdout)["mean"] == pytest.approx(ev["best"]["mean"])
    # runs/ablations gone (a fresh clone): the row comes from the packaged folder
    r = subprocess.run(table + ["--runs", str(tmp_path / "gone")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    row = next(ln for ln in r.stdout.splitlines() if ln.startswith(f"| {name} |"))
    metrics = [json.loads(x) for x in (runs / name / "metrics.jsonl").read_text().splitlines()]
    assert f"| finished | {len(metrics)} |" in row
    assert f"{ev['best']['mean']:.1f} ± {ev['best']['std']:.1f} (3 episodes, k {ev['best']['k']})" in row


def test_package_keeps_returns_adds_them_to_old_packages_and_runs_pair_on_their_seeds(finished_run, tmp_path):
    runs, out, name, aac = finished_run
    abl = tmp_path / "abl"
    pkg = [sys.executable, str(BENCH / "package.py")]
    r = subprocess.run(pkg + ["run", name, "--eval-only", "--runs", str(runs), "--out", str(abl), "--episodes", "3",
                              "--aac", aac], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ev = json.loads((abl / name / "eval.json").read_text())
    for p in ("best", "ensemble"):  # the per-episode returns the summary came from
        assert len(ev[p]["returns"]) == 3 and sum(ev[p]["returns"]) / 3 == pytest.approx(ev[p]["mean"])
    # an eval.json packaged before returns were kept: its own commands give them back, checked on the mean
    kept = {p: ev[p].pop("returns") for p in ("best", "ensemble")}
    (abl / name / "eval.json").write_text(json.dumps(ev))
    r = subprocess.run(pkg + ["add-returns", name, "--runs", str(runs), "--out", str(abl), "--aac", aac],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "returns added for best, ensemble" in r.stdout, r.stderr
    back = json.loads((abl / name / "eval.json").read_text())
    assert {p: back[p]["returns"] for p in kept} == kept
    ev["best"]["mean"] += 1.0  # a record the commands no longer reproduce: refused, nothing written
    (abl / name / "eval.json").write_text(json.dumps(ev))
    r = subprocess.run(pkg + ["add-returns", name, "--runs", str(runs), "--out", str(abl), "--aac", aac],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "not the same evaluation" in r.stderr
    assert "returns" not in json.loads((abl / name / "eval.json").read_text())["best"]

    compare, tables = importlib.import_module("aactool.compare"), bench("tables")
    ref = {"eval_seeds": 2**31, "best": {"returns": [10.0, 20.0, 30.0]}, "ensemble": {"returns": [1.0, 2.0, 3.0]}}
    other = {"eval_seeds": 2**31, "best": {"returns": [11.0, 22.0, 30.0]}, "ensemble": {"returns": [1.0, 2.0, 3.0]}}
    m, se = compare.paired(other, ref, "best")  # differences 1, 2, 0
    assert m == pytest.approx(1.0) and se == pytest.approx(1 / 3 ** 0.5)
    assert compare.paired(other, ref, "ensemble") == (0.0, 0.0)
    assert compare.paired({**other, "eval_seeds": 0}, ref, "best") is None  # other seeds: no pairing
    assert compare.paired(other, {**ref, "best": {}}, "best") is None  # packaged without returns
    cell = tables._paired_cell({"reference": "inventory-paper", "best": (m, se), "ensemble": (-2.5, 0.093)})
    assert cell == "+1.00 ± 0.58, -2.500 ± 0.093 vs inventory-paper"


def test_tables_paper_pairs_each_aac_run_with_its_sac_run_on_the_shared_seeds(tmp_path):
    tables = bench("tables")
    def put(name, best, ens, seeds=2**31):
        (tmp_path / name).mkdir()
        (tmp_path / name / "eval.json").write_text(json.dumps(
            {"eval_seeds": seeds, "best": {"returns": best, "episodes": len(best)}, "ensemble": {"returns": ens}}))
    put("ib70-sac-100k", [-190_000.0, -180_000.0, -185_000.0], [-190_000.0, -180_000.0, -185_000.0])
    put("ib70-aac-100k", [-192_000.0, -183_000.0, -186_000.0], [-190_000.0, -180_000.0, -185_000.0])
    put("inventory-sac-500k", [380.0, 390.0], [380.0, 390.0])
    put("inventory-aac-500k", [400.0, 410.0], [400.0, 410.0], seeds=0)  # evaluated on other seeds: no pairing
    lines = {ln.split(" − ")[0]: ln for ln in tables.paired_lines(tmp_path)}
    # differences -2000, -3000, -1000 (×1e-3: -2 ± 0.58); the ensembles' are all 0
    assert lines["ib70-aac-100k"] == ("ib70-aac-100k − ib70-sac-100k, paired over 3 fresh episodes (×1e-3): "
                                      "best member -2 ± 0.58, ensemble +0 ± 0")
    assert "package.py add-returns" in lines["inventory-aac-500k"]
    assert lines["newsvendor-aac-500k"].endswith("newsvendor-sac-500k and newsvendor-aac-500k not packaged yet")
    assert lines["ib70-aac-300k"].endswith("ib70-sac-300k and ib70-aac-300k not packaged yet")  # the budget check
    # any two packaged runs, in the first one's scale (an IB name: ×1e-3), from the command line too
    put("ib70-sac-300k", [-189_000.0, -181_000.0, -184_000.0], [-189_000.0, -181_000.0, -184_000.0])
    want = ("ib70-sac-300k − ib70-sac-100k, paired over 3 fresh episodes (×1e-3): best member +0.3333 ± 0.67, "
            "ensemble +0.3333 ± 0.67")  # differences +1000, -1000, +1000: se sqrt(4/9)
    assert tables.pair_line("ib70-sac-300k", "ib70-sac-100k", tmp_path) == want
    r = subprocess.run([sys.executable, str(BENCH / "tables.py"), "paper", "--pair", "ib70-sac-300k", "ib70-sac-100k",
                        "--results", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == want, r.stderr


def test_tables_ablations_shortens_a_long_runs_fitness_to_its_mean_and_last_epochs():
    _fitness_cell = bench("tables")._fitness_cell
    assert _fitness_cell([-1.5, None, -2.0]) == "-1.5, –, -2"  # a short run: every epoch
    cell = _fitness_cell([float(i) for i in range(100)] + [None])  # a SAC run's 100 epochs, one all-diverged
    assert cell == "mean of 101 epochs 49.5; last 5: 96, 97, 98, 99, –"


def test_training_spread_ranks_the_final_epoch_among_the_last_ones(tmp_path):
    spread = bench("training_spread").spread
    s = spread([-9.0, -5.0, None, -1.0, -3.0], last=4)  # window: -5, -1, -3 (the all-diverged epoch left out)
    assert (s["window"], s["min"], s["max"], s["final"], s["final_rank"]) == (3, -5.0, -1.0, -3.0, 2)
    assert s["mean"] == pytest.approx(-3.0) and s["median"] == -3.0
    assert spread([-9.0, -5.0, None, -1.0, -3.0], last=4, at_least=[-3.0, 0.0])["at_least"] == [2, 0]  # -1 and -3
    with pytest.raises(ValueError):
        spread([-1.0, None], last=2)
    run = tmp_path / "results" / "x-sac-1k"
    run.mkdir(parents=True)
    (run / "metrics.jsonl").write_text("".join(json.dumps({"epoch": i + 1, "fitness/best": f}) + "\n"
                                               for i, f in enumerate([-4.0, -2.0, -3.0])))
    r = subprocess.run([sys.executable, str(BENCH / "training_spread.py"), "x-sac-1k", "--last", "2", "--runs",
                        str(tmp_path / "gone"), "--results", str(tmp_path / "results"), "--scale", "10",
                        "--at-least", "-25"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    # epochs 2-3 (-2, -3) times 10; the threshold is in the printed scale: -2 reaches -2.5, -3 does not
    assert "| x-sac-1k | 3 | -25.0 | -25.0 | -30.0 | -20.0 | -30.0 | 2 of 2 | 1 of 2 |" in r.stdout


def test_search_edges_counts_members_at_each_end_of_the_runs_own_ranges(tmp_path):
    from aactool.config import HParamRange
    from aactool.evolution import range_edges
    space = {"g": HParamRange(-6.5, -1.0, 0.5), "k": HParamRange(1, 5, 2)}
    pop = [{"g": -1.0, "k": 1}, {"g": -1.0, "k": 5}, {"g": -3.0, "k": 5}, {"g": -6.5, "k": 2}]
    e = range_edges(pop, space)
    assert (e["g"]["at_min"], e["g"]["at_max"], e["g"]["median"]) == (1, 2, -2.0)
    assert (e["k"]["at_min"], e["k"]["at_max"], e["k"]["median"]) == (1, 2, 3.5)
    # the command reads the range from the run's config: k_max 3 and a g override move both edges
    run = tmp_path / "results" / "x-aac-1k"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("k_max: 3\nsearch_space: {g: {max: -2.0}}\n")
    hp = [{"a": 1, "c": 40, "k": 3, "g": -2.0, "h": 1.75}, {"a": 2, "c": 5, "k": 3, "g": -3.0, "h": 0.25}]
    (run / "metrics.jsonl").write_text("".join(json.dumps({"epoch": ep, "best_member": b, "hparams": hp}) + "\n"
                                               for ep, b in ((1, 1), (2, 0))))
    r = subprocess.run([sys.executable, str(BENCH / "search_edges.py"), "x-aac-1k", "--runs", str(tmp_path / "gone"),
                        "--results", str(tmp_path / "results")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "x-aac-1k, epoch 2, 2 members:" in r.stdout
    assert "k [1, 3]: 0 at min, 2 at max" in r.stdout and "g [-6.5, -2]: 0 at min, 1 at max" in r.stdout
    assert "c [1, 40]: 0 at min, 1 at max" in r.stdout and "h [0.25, 1.75]: 1 at min, 1 at max" in r.stdout
    assert f"median gamma {1 - math.exp(-2.5):.3f}" in r.stdout
    # both members at k's max (k_max 3): a note with the fix; one of two at c's max is no note
    assert "2 of 2 members sit at k = 3, the longest action persistence" in r.stdout and "--set k_max=6" in r.stdout
    assert "members sit at c =" not in r.stdout
    # each epoch's own best member: member 1 (g -3) in epoch 1, member 0 (g -2) in epoch 2
    assert f"1: {1 - math.exp(-3.0):.3f}, 2: {1 - math.exp(-2.0):.3f}" in r.stdout
    sac = tmp_path / "results" / "x-sac-1k"  # every hparam fixed, g too: no row, and no crash on the gamma
    sac.mkdir()
    (sac / "config.yaml").write_text("k_max: 3\nfixed_hparams: {a: 1, c: 1, k: 1, g: -4.6, h: 1.0}\n")
    (sac / "metrics.jsonl").write_text(json.dumps({"epoch": 1, "best_member": 0, "hparams": hp[:1]}) + "\n")
    r = subprocess.run([sys.executable, str(BENCH / "search_edges.py"), "x-sac-1k", "--runs", str(tmp_path / "gone"),
                        "--results", str(tmp_path / "results")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "x-sac-1k, epoch 1, 1 members: none searched (all fixed)\n" in r.stdout, r.stderr
    bad = subprocess.run([sys.executable, str(BENCH / "search_edges.py"), "x-aac-1k", "--epoch", "9", "--runs",
                          str(tmp_path / "gone"), "--results", str(tmp_path / "results")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "--epoch 9: x-aac-1k has epochs 1-2" in bad.stderr


def test_tables_anchor_pairs_lot_sizing_rows_against_the_tuned_s_S_and_has_no_gap_without_a_bound(tmp_path):
    """The lot-sizing rows (the domain with no tuned configuration): paired against the (s,S) its anchored
    run starts from, on the same 100 fresh seeds; no oracle, so no "gap closed"; an anchored run whose
    (s,S) is not the reference's is refused, not paired against the wrong rule."""
    results = tmp_path / "res"
    results.mkdir()
    for d in ("newsvendor", "inventory"):  # the bounds, as committed (not computed again here)
        shutil.copy(BENCH / "results" / "anchor" / f"oracle-{d}.json", results)
    seed0 = 2**31
    ref = [float(i % 7) for i in range(100)]
    params = {"s": 40.5, "S": 150.25}
    (results / "lot-sizing-s-S.json").write_text(json.dumps(
        {"heuristic": "(s,S)", "params": params, "seeds": [seed0, seed0 + 99], "mean": sum(ref) / 100,
         "returns": ref}))
    for name, shift, anchored in (("lot-sizing-anchored-100k-s0", 2.0, True), ("lot-sizing-none-100k-s0", -1.0, False)):
        pkg = results / name
        pkg.mkdir()
        rets = [r + shift + (0.5 if i % 2 else -0.5) for i, r in enumerate(ref)]
        pkg.joinpath("eval.json").write_text(json.dumps(
            {"eval_seeds": seed0, "best": {"mean": sum(rets) / 100, "returns": rets},
             "ensemble": {"mean": sum(rets) / 100, "returns": rets}}))
        pkg.joinpath("config.yaml").write_text(yaml.safe_dump({"anchor_params": params} if anchored else {}))
    table = [sys.executable, str(BENCH / "tables.py"), "anchor", "--runs", str(tmp_path / "runs"), "--results",
             str(results)]
    r = subprocess.run(table, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in r.stdout.splitlines() if "lot-sizing-" in line}
    se = 0.5 / math.sqrt(100) * math.sqrt(100 / 99)  # differences ±0.5 around the shift: sample s.e.
    anchored = rows["lot-sizing-anchored-100k-s0"]
    assert anchored[3] == f"+2.00 ± {se:.2f}" and anchored[4] == "– (no oracle)"
    assert anchored[8] == f"+2.00 ± {se:.2f}"  # best − its anchor: the same (s,S)
    none = rows["lot-sizing-none-100k-s0"]
    assert none[3] == f"-1.00 ± {se:.2f}" and none[8] == "–"
    assert f"lot-sizing (×1): tuned (s,S) {sum(ref) / 100:.2f} over the same 100 fresh episodes\n" in r.stdout
    assert "best − tuned heuristic" in r.stdout.splitlines()[0]
    (results / "lot-sizing-anchored-100k-s0" / "config.yaml").write_text(yaml.safe_dump({"anchor_params": {"s": 1, "S": 2}}))
    r = subprocess.run(table, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "lot-sizing-anchored-100k-s0: anchored at (s,S) {" in r.stderr
    assert "not the reference's {'s': 40.5, 'S': 150.25}" in r.stderr


def test_tables_anchor_measures_the_share_of_the_gap_to_newsvendors_optimum(tmp_path):
    """Newsvendor's oracle file holds the optimum (labelled): one that holds the old bound, or says
    nothing, is computed again; a row's "gap closed" is (policy − base-stock) / (optimum − base-stock),
    the ratio of the paired means, with the delta-method s.e."""
    tables = bench("tables")
    committed = json.loads((BENCH / "results" / "anchor" / "oracle-newsvendor.json").read_text())
    assert committed["oracle_label"].startswith("optimum") and committed["seeds"][0] == 2**31
    bound = json.loads((BENCH / "results" / "anchor" / "bound-newsvendor.json").read_text())
    assert bound["mean"] > committed["mean"] and bound["oracle_label"].startswith("perfect-information bound")
    base, orc = tables.reference("newsvendor", BENCH / "results" / "anchor")
    rets = [b + 0.25 * (o - b) + (100.0 if i % 2 else -100.0)
            for i, (b, o) in enumerate(zip(base["returns"], orc["returns"]))]
    d = [r - b for r, b in zip(rets, base["returns"])]
    g = [o - b for o, b in zip(orc["returns"], base["returns"])]
    share = sum(d) / sum(g)
    assert share == pytest.approx(0.25, abs=0.01)
    se = math.sqrt(sum((x - share * y) ** 2 for x, y in zip(d, g)) / 999 / 1000) / (sum(g) / 1000)
    assert tables.share_cell(rets, base, orc) == f"{share:+.1%} ± {se:.1%}" and se > 0
    stale = tmp_path / "res"
    stale.mkdir()
    (stale / "oracle-newsvendor.json").write_text(json.dumps({**bound, "oracle_label": None}))
    again = tables.oracle_file("newsvendor", stale)
    assert again["oracle_label"] == committed["oracle_label"]
    assert again["returns"] == pytest.approx(committed["returns"], rel=1e-12)


def test_tables_anchor_says_whether_the_bar_is_met_seed_by_seed(tmp_path):
    """The bar under the table: a seed counts only when packaged and ahead of the tuned base-stock by
    2 s.e. (paired); the bar is met only when every seed of both domains, 100k and 500k, is."""
    tables = bench("tables")
    results = tmp_path / "res"
    results.mkdir()
    for d in ("newsvendor", "inventory"):
        shutil.copy(BENCH / "results" / "anchor" / f"oracle-{d}.json", results)
    refs = {d: tables.reference(d, results) for d in ("newsvendor", "inventory")}

    def package(name, domain, shift):
        base = refs[domain][0]["returns"]
        rets = [b + shift + (1.0 if i % 2 else -1.0) for i, b in enumerate(base)]  # s.e. about 1/sqrt(n)
        (results / name).mkdir(exist_ok=True)
        (results / name / "eval.json").write_text(json.dumps(
            {"eval_seeds": 2**31, "best": {"mean": sum(rets) / len(rets), "returns": rets},
             "ensemble": {"mean": sum(rets) / len(rets), "returns": [r - shift for r in rets]}}))

    rows = tables.anchor_names()
    for d, c in tables.BAR.items():
        for s in (0, 1, 2):
            package(f"{d}-{c}-100k-s{s}", d, 1.0)
    lines = tables.bar(rows, results, refs)
    assert "newsvendor fractile 100k: 3 of 3 seeds packaged; ahead of the tuned base-stock by >= 2 s.e.: " \
           "best member 3, ensemble 0" in lines
    assert lines[1].startswith("newsvendor fractile 500k: 0 of 1 seeds packaged")
    assert lines[-1].endswith("not yet")  # the 500k rows are missing
    for d, c in tables.BAR.items():
        package(f"{d}-{c}-500k-s0", d, 1.0)
    assert tables.bar(rows, results, refs)[-1].endswith(": met")
    package("inventory-horizon-100k-s1", "inventory", 0.1)  # 0.1 over, s.e. 0.1: not 2 s.e. ahead
    lines = tables.bar(rows, results, refs)
    assert "inventory horizon 100k: 3 of 3 seeds packaged; ahead of the tuned base-stock by >= 2 s.e.: " \
           "best member 2, ensemble 0" in lines and lines[-1].endswith("not yet")


def test_tables_anchor_pairs_each_ablation_against_its_own_anchor():
    """The residual-only ablation keeps its configuration's rule (fractile, horizon), so "best − its
    anchor" pairs it against that rule, not base-stock; the scaling-only one has no anchor."""
    tables = bench("tables")
    results = BENCH / "results" / "anchor"
    base = {"returns": [0.0] * 1000}
    for domain, rule in (("newsvendor", "newsvendor-fractile.json"), ("inventory", "inventory-base-stock-horizon.json")):
        got = tables.anchor_returns(domain, "residual-only", results, base, results)
        assert got == json.loads((results / rule).read_text())["returns"]
        assert tables.anchor_returns(domain, "scaling-only", results, base, results) is None
        assert tables.anchor_returns(domain, "anchored2", results, base, results) is base["returns"]


@pytest.mark.parametrize("scale", [1e-4, 5.0])
def test_correction_profile_moves_are_the_policy_minus_the_clipped_rule_at_each_period(tmp_path, scale):
    """--moves on an inventory run: every period of every episode is there once, and the moves
    stay within the correction's reach (a rule read at another state than the policy's moves by
    far more than a 1e-4 reach)."""
    pytest.importorskip("aac_orgym")
    import aactool
    params = json.loads((ROOT / "benchmarks/results/anchor/inventory-base-stock-horizon-1000.json").read_text())["params"]
    run = aactool.train({"domain": "inventory", "env_kwargs": {"observe_periods_left": True}, "algo": "sac",
                         "total_steps": 60, "epoch_steps": 30, "warmup_steps": 30, "hidden": 16, "eval_episodes": 1,
                         "batch_size": 16, "device": "cpu", "seed": 1, "anchor": "base-stock-horizon",
                         "anchor_params": params, "anchor_scale": scale, "obs_scaling": "bounds",
                         "run_dir": str(tmp_path / "run")}).path
    got = bench("correction_profile").moves(str(run), episodes=3, seed=2**31 + 5000)
    assert sorted(got) == list(range(1, 31)) and all(n == 3 for _, _, n in got.values())
    worst = max(max(abs(m), sd) for mean, sds, _ in got.values() for m, sd in zip(mean, sds))
    assert worst <= scale * 1.001 + 1e-4
    if scale > 1:
        assert worst > 1e-3  # a trained correction does move the orders
