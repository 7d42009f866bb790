"""The tooling that carries the paper's long runs across restarts, run as a restart runs it:
``benchmarks/resumable.sh`` (start, resume, skip, lock, one log per run), and
``paper_results.py`` -> ``paper_table.py`` / ``paper_log.py`` on a finished (tiny) run."""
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

FAKE_AAC = """#!/usr/bin/env bash
# records its arguments; "trains" by writing run.json (and a checkpoint), fails when FAKE_FAIL is set
echo "$*" >> "$FAKE_CALLS"
dir=""; prev=""
for a in "$@"; do { [ "$prev" = --run-dir ] || [ "$prev" = --resume ]; } && dir=$a; prev=$a; done
mkdir -p "$dir"; echo "epoch table of $dir"
[ -n "${FAKE_FAIL:-}" ] && { echo "boom" >&2; exit 3; }
steps=""; prev=""
for a in "$@"; do [ "$prev" = --steps ] && steps=$a; prev=$a; done
case " $* " in *" --resume "*) [ -n "$steps" ] && echo "total_steps: $steps" > "$dir/config.yaml" ;; esac
touch "$dir/checkpoint.pt"
[ -n "${FAKE_METRICS:-}" ] && printf '%s\n' "$FAKE_METRICS" > "$dir/metrics.jsonl"
echo '{"status": "finished"}' > "$dir/run.json"
"""


def _one(tmp_path, name, *args, fail=False, root="root"):
    aac = tmp_path / "aac"
    if not aac.exists():
        aac.write_text(FAKE_AAC)
        aac.chmod(0o755)
    env = {**os.environ, "AAC": str(aac), "FAKE_CALLS": str(tmp_path / "calls.txt"), "FAKE_FAIL": "1" if fail else ""}
    script = f'. "{BENCH}/resumable.sh"; hold "$R"; one "$R" {name} {" ".join(args)}; echo after'
    return subprocess.run(["bash", "-c", script], env={**env, "R": str(tmp_path / root)}, capture_output=True,
                          text=True, timeout=60)


def test_resumable_starts_then_skips_resumes_and_stops_on_failure(tmp_path):
    r = _one(tmp_path, "a", "--domain", "x", "--steps", "9")
    assert r.returncode == 0, r.stderr
    assert "a: start with" in r.stdout and "a: finished" in r.stdout and r.stdout.rstrip().endswith("after")
    assert "epoch table" not in r.stdout  # the training's own output goes to its log
    assert (tmp_path / "root" / "a.log").read_text().startswith("epoch table of")
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert calls == [f"train --domain x --steps 9 --set checkpoint_seconds=300 --run-dir {tmp_path}/root/a -q"]
    assert (tmp_path / "root" / ".code-a").read_text().strip() == str(tmp_path / "aac")  # the run's pinned code

    r = _one(tmp_path, "a", "--domain", "x")
    assert "a: finished" in r.stdout and len((tmp_path / "calls.txt").read_text().splitlines()) == 1  # skipped

    (tmp_path / "root" / "a" / "run.json").write_text('{"status": "interrupted"}')
    r = _one(tmp_path, "a", "--domain", "other")
    assert "a: resume with" in r.stdout
    assert (tmp_path / "calls.txt").read_text().splitlines()[-1] == f"train --resume {tmp_path}/root/a -q"

    r = _one(tmp_path, "b", "--domain", "x", fail=True)
    assert r.returncode == 1 and "after" not in r.stdout
    assert "b: stopped (exit 3" in r.stdout and "boom" in r.stdout  # the log's tail says why


def test_resumable_hold_lets_one_invocation_work_in_a_root(tmp_path):
    (tmp_path / "root").mkdir()
    first = subprocess.Popen(["bash", "-c", f'. "{BENCH}/resumable.sh"; hold "$R"; echo held; exec sleep 20'],
                             env={**os.environ, "AAC": "/bin/true", "R": str(tmp_path / "root")},
                             stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().strip() == "held"
        r = _one(tmp_path, "a", "--domain", "x")
        assert r.returncode == 0 and "in use by another invocation" in r.stdout
        assert not (tmp_path / "calls.txt").exists()  # nothing trained
    finally:
        first.kill()
        first.wait()


def test_missing_pinned_code_is_made_from_the_commit_its_name_ends_in(tmp_path):
    """A fresh clone has main's commits but no runs/: the pinned worktree (and, here, a stand-in
    venv) is made again at the commit its directory names, then used; a name whose commit the
    repository lacks is a one-line error."""
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode:
        pytest.skip("not a git checkout")
    commit = head.stdout.strip()
    pin = tmp_path / f"paper-code-{commit[:7]}"
    fake = tmp_path / "fake-aac"
    fake.write_text('#!/bin/sh\necho pinned "$*"\n')
    fake.chmod(0o755)
    env = {**os.environ, "AAC": str(pin / ".venv" / "bin" / "aac"), "R": str(tmp_path / "root"),
           "PIN_INSTALL": f"mkdir -p .venv/bin && cp {fake} .venv/bin/aac"}
    try:
        r = subprocess.run(["bash", "-c", f'. "{BENCH}/resumable.sh"; "$AAC" train x'], env=env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "pinned code:" in r.stdout and r.stdout.rstrip().endswith("pinned train x")
        got = subprocess.run(["git", "-C", str(pin), "rev-parse", "HEAD"], capture_output=True, text=True)
        assert got.stdout.strip() == commit
        r = subprocess.run(["bash", "-c", f'. "{BENCH}/resumable.sh"; echo ready'], env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.stdout.strip() == "ready"  # there now: nothing made again
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(pin)], capture_output=True)
    bad = {**env, "AAC": str(tmp_path / "paper-code-0000000" / ".venv" / "bin" / "aac")}
    r = subprocess.run(["bash", "-c", f'. "{BENCH}/resumable.sh"; echo after'], env=bad,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "names commit 0000000, which this repository does not have" in r.stdout
    assert "after" not in r.stdout


FAKE_PYTHON = """#!/usr/bin/env bash
# stands in for `python benchmarks/paper_results.py NAME --runs R --out O`: writes O/NAME/eval.json;
# and for paper_recover.py NAME --runs R --results O (writes R/NAME/run.json) and NAME --results O --check F
case "$1" in *ablation_table.py)  # --runs R --package NAME --out O --episodes N
    echo "package-ablation $5" >> "$FAKE_CALLS"; mkdir -p "$7/$5" && echo '{}' > "$7/$5/eval.json"; exit 0;;
esac
case "$1" in *paper_recover.py)
    case " $* " in *" --check "*) echo "check $2" >> "$FAKE_CALLS"; exit 0;; esac
    echo "recover $2" >> "$FAKE_CALLS"; mkdir -p "$4/$2" && echo '{"status": "finished"}' > "$4/$2/run.json"; exit 0;;
esac
echo "package $2" >> "$FAKE_CALLS"
[ "$2" = "${FAKE_PKG_FAIL:-}" ] && exit 2
mkdir -p "$6/$2" && echo '{}' > "$6/$2/eval.json"
"""


ABLATIONS = ["ib70-reward-scale-0.01", "ib70-reward-scale-1", "ib70-sac-bf16", "ib70-sr-anchor-none", "inventory-paper",
             "inventory-log-std-tanh", "inventory-init-orthogonal", "inventory-alpha-grad-alpha",
             "inventory-int-steps-2-5", "inventory-sr-anchor-none", "inventory-published", "inventory-paper-seed-1",
             "inventory-wide-g-h"]


PAPER = ["newsvendor-aac-500k", "inventory-aac-500k", "newsvendor-sac-500k", "inventory-sac-500k", "ib70-aac-100k",
         "ib100-aac-100k", "ib70-sac-100k", "ib100-sac-100k", "ib70-sac-300k", "ib70-aac-300k"]  # the queue's own


def _trained(calls):
    return [c.split("--run-dir ")[1].split()[0].rsplit("/", 1)[1] for c in calls if c.startswith("train")
            and "--run-dir " in c]


def _queue(tmp_path, **env):
    bin_ = tmp_path / "bin"
    bin_.mkdir(exist_ok=True)
    for name, text in (("aac", FAKE_AAC), ("python", FAKE_PYTHON)):
        (bin_ / name).write_text(text)
        (bin_ / name).chmod(0o755)
    env = {**os.environ, "AAC": str(bin_ / "aac"), "FAKE_CALLS": str(tmp_path / "calls.txt"),
           "PAPER_RUNS": str(tmp_path / "runs"), "PAPER_RESULTS": str(tmp_path / "results"),
           "ABLATION_RUNS": str(tmp_path / "ablation-runs"), "ABLATION_RESULTS": str(tmp_path / "ablation-results"), **env}
    return subprocess.run(["bash", str(BENCH / "paper_runs.sh")], env=env, capture_output=True, text=True,
                          timeout=120)


def test_paper_queue_trains_and_packages_every_run_once(tmp_path):
    (tmp_path / "runs" / ".claims-1").mkdir(parents=True)  # left by a killed invocation
    (tmp_path / "runs" / ".claims-1" / "inventory-aac-500k").mkdir()
    r = _queue(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    trained = _trained(calls)
    names = PAPER
    assert sorted(trained) == sorted(names + ABLATIONS) and trained[0] == names[0]  # each once, the headline first
    assert sorted(c.split()[1] for c in calls if c.startswith("package ")) == sorted(names)
    assert [c.split()[1] for c in calls if c.startswith("package-ablation ")] == ABLATIONS  # each as it finishes
    assert all((tmp_path / "ablation-runs" / a / "run.json").exists() for a in ABLATIONS)
    inv = next(c for c in calls if "/inventory-paper " in c)
    assert "--domain inventory --steps 50000" in inv and "--threads 2" in inv and "--precision auto" in inv
    assert "--seed 0 " in inv and "--seed" not in inv.replace("--seed 0 ", "")
    seed1 = next(c for c in calls if "/inventory-paper-seed-1 " in c)  # the same run, the other training seed
    assert seed1.replace("--seed 1 ", "--seed 0 ").replace("inventory-paper-seed-1", "inventory-paper") == inv
    ib = next(c for c in calls if "/ib100-sac-100k " in c)
    assert "--domain industrial-benchmark --steps 100000 --env-kwargs setpoint=100 --algo sac" in ib
    assert "--threads 2" in ib and "--precision auto" in ib and "--threads" not in calls[0]  # one lane: 2 cores
    assert trained[1:] == ["ib70-sac-100k", "ib100-sac-100k", "newsvendor-sac-500k", "inventory-sac-500k",
                           "ib70-aac-100k", "ib100-aac-100k", *ABLATIONS, "inventory-aac-500k",
                           "ib70-sac-300k", "ib70-aac-300k"]  # one at a time, shortest first; the budget check last
    sac3 = next(c for c in calls if "/ib70-sac-300k " in c)  # the same 300k steps as ib70-aac-300k
    assert "--threads 2 --domain industrial-benchmark --steps 300000 --env-kwargs setpoint=70 --algo sac " in sac3
    assert not list((tmp_path / "runs").glob(".claims-*"))

    again = _queue(tmp_path)  # all finished and packaged: nothing to do
    assert again.returncode == 0 and (tmp_path / "calls.txt").read_text().splitlines() == calls


def test_paper_queue_leaves_a_packaged_run_alone_on_a_new_machine(tmp_path):
    # the headline's results are committed, but runs/paper is gone (a fresh clone)
    (tmp_path / "results" / "newsvendor-aac-500k").mkdir(parents=True)
    (tmp_path / "results" / "newsvendor-aac-500k" / "eval.json").write_text("{}")
    r = _queue(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "newsvendor-aac-500k: packaged already" in r.stdout
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert not any("newsvendor-aac-500k" in c for c in calls)  # neither trained nor packaged again
    assert sum(c.startswith("train") for c in calls) == len(PAPER) - 1 + len(ABLATIONS)


def test_paper_queue_recovers_a_run_whose_packaging_a_new_machine_cut_off(tmp_path):
    # trained and exported, then the machine went: no eval.json, and runs/paper is gone
    res = tmp_path / "results" / "ib70-aac-100k"
    res.mkdir(parents=True)
    for f in ("policy.onnx", "policy.json", "sweep-k.json"):
        (res / f).write_text("x")
    r = _queue(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert not any("/ib70-aac-100k " in c for c in calls if c.startswith("train"))  # not trained again
    i = calls.index("recover ib70-aac-100k")
    assert calls[i + 1:i + 3] == ["package ib70-aac-100k", "check ib70-aac-100k"]
    assert sum(c.startswith("train") for c in calls) == len(PAPER) - 1 + len(ABLATIONS)
    # a run that still has its checkpoint is resumed, even where an export is there
    res2 = tmp_path / "results" / "ib100-aac-100k"
    res2.mkdir(exist_ok=True)  # packaged by the first invocation
    (res2 / "policy.onnx").write_text("x"), (res2 / "policy.json").write_text("x")
    (tmp_path / "runs" / "ib100-aac-100k" / "run.json").write_text('{"status": "running"}')
    (tmp_path / "results" / "ib100-aac-100k" / "eval.json").unlink(missing_ok=True)
    r = _queue(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    new = (tmp_path / "calls.txt").read_text().splitlines()[len(calls):]
    assert new[0].startswith("train --resume ") and "ib100-aac-100k" in new[0] and "recover ib100-aac-100k" not in new
    assert not any(c.startswith("package-ablation") for c in new)  # packaged already: not trained or packaged again


def test_paper_queue_goes_on_past_a_failed_packaging_and_says_so(tmp_path):
    r = _queue(tmp_path, FAKE_PKG_FAIL="ib70-aac-100k", PAPER_LANES="2")  # two workers, one thread each
    assert r.returncode == 1
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert all("--threads 1" in c for c in calls if c.startswith("train") and "/newsvendor-aac-500k " not in c)
    assert "ib70-aac-100k: packaging failed" in r.stdout and "ib100-sac-100k: packaged" in r.stdout
    assert not (tmp_path / "results" / "ib70-aac-100k").exists()
    r = _queue(tmp_path)  # the next invocation packages what is missing, and trains nothing again
    assert r.returncode == 0 and "ib70-aac-100k: packaged" in r.stdout
    assert sum(c.startswith("train") for c in (tmp_path / "calls.txt").read_text().splitlines()) == len(PAPER) + len(ABLATIONS)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A tiny finished newsvendor AAC run under the name of the headline run, packaged by
    paper_results.py with this checkout's own `aac` as the pinned code."""
    aac = shutil.which("aac") or str(Path(sys.executable).parent / "aac")
    if not Path(aac).exists():
        pytest.skip("no `aac` on PATH")
    if subprocess.run(["git", "-C", str(Path(aac).parent.parent.parent), "rev-parse", "HEAD"],
                      capture_output=True).returncode:
        pytest.skip("the `aac` here is not in a git checkout (paper_results records the commit)")
    pytest.importorskip("aac_orgym")
    import aactool

    tmp = tmp_path_factory.mktemp("paper")
    runs, out = tmp / "runs", tmp / "results"
    name = "newsvendor-aac-500k"
    aactool.train({"domain": "newsvendor", "population": 2, "total_steps": 2 * 40, "epoch_steps": 20,
                   "warmup_steps": 40, "hidden": 16, "batch_size": 8, "eval_episodes": 1, "k_max": 2,
                   "device": "cpu", "run_dir": str(runs / name), "runs_root": str(runs)})  # not ./runs/latest
    (runs / f".code-{name}").write_text(aac + "\n")
    r = subprocess.run([sys.executable, str(BENCH / "paper_results.py"), name, "--runs", str(runs), "--out", str(out),
                        "--episodes", "3", "--sweep-episodes", "2"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return runs, out, name


def test_paper_results_packages_a_finished_run(finished_run):
    runs, out, name = finished_run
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
    # every number can be made again with the command beside it
    again = subprocess.run(ev["commands"]["ensemble"].split() + ["--json"], capture_output=True, text=True,
                           cwd=ROOT, timeout=120)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["mean"] == pytest.approx(ev["ensemble"]["mean"])


def test_paper_table_and_log_read_the_packaged_run(finished_run, tmp_path):
    runs, out, name = finished_run
    paper_log, paper_table = bench("paper_log"), bench("paper_table")
    readme = (ROOT / "docs" / "results" / "paper.md").read_text()
    new, changed = paper_table.fill(readme, out, runs)
    ev = json.loads((out / name / "eval.json").read_text())
    row = next(c for c in changed if c.startswith("Newsvendor AAC"))
    ens = ev["ensemble"]
    assert f"ensemble {paper_table._num(ens['mean'], 1e-4)} ± {paper_table._num(ens['std'], 1e-4)}" in row
    precision = yaml.safe_load((out / name / "config.yaml").read_text())["precision"]
    assert f"(3 episodes, k {ens['k']}, {precision})" in row
    one = tmp_path / "one" / "ib70-sac-100k"  # a 1-member run: one figure, not ensemble and member
    one.mkdir(parents=True)
    member = {"mean": -186_812.0, "std": 512.0, "max": -185_300.0, "episodes": 100, "k": 1}
    (one / "eval.json").write_text(json.dumps({"best": member, "ensemble": member}))
    (one / "config.yaml").write_text("population: 1\nprecision: fp32\n")
    assert paper_table.cell(one.name, 1e-3, one.parent, tmp_path) == "-186.8 ± 0.51, max -185.3 (100 episodes, k 1, fp32)"
    assert all("queued" in c for c in changed if c != row)  # the others have not run here

    log = (ROOT / "benchmarks" / "results" / "paper" / "README.md").read_text()
    new, done = paper_log.fill(log, runs, out, most=60)
    assert set(done) == set(paper_log.SCALE)
    line = next(ln for ln in new.split("\n") if ln.startswith(f"| {name} |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2] == f"finished; results in [`{name}/`]({name}/) (notes 1, 2)"  # the row's notes kept
    assert cells[3] == "2 of 2"
    metrics = [json.loads(x) for x in (runs / name / "metrics.jsonl").read_text().splitlines()]
    assert cells[4] == "1-2: " + ", ".join(f"{m['fitness/best'] * 1e-4:+.2f}" for m in metrics) + " (×1e-4)"
    assert cells[5].endswith(f"; {metrics[-1]['wall_time'] / 3600:.1f} h in all")
    assert cells[6].endswith(" UTC")


def test_paper_log_in_a_fresh_clone_reads_packaged_runs_from_their_results(finished_run, tmp_path):
    """runs/paper is gone: a packaged run's row is rebuilt from its committed metrics (its end
    time as written), and a run that was training is queued again rather than "running"."""
    runs, out, name = finished_run
    paper_log = bench("paper_log")
    log = (ROOT / "benchmarks" / "results" / "paper" / "README.md").read_text()
    there, _ = paper_log.fill(log, runs, out, most=60)
    row = [ln for ln in there.split("\n") if ln.startswith(f"| {name} |")][0]
    other = "inventory-sac-500k"
    lines = [ln if not ln.startswith(f"| {other} |") else f"| {other} | 500,000 | running (abc1234) | 3 of 1000 | x | y | z |"
             for ln in there.split("\n")]
    gone, _ = paper_log.fill("\n".join(lines), tmp_path / "fresh-clone", out, most=60)
    assert [ln for ln in gone.split("\n") if ln.startswith(f"| {name} |")] == [row]
    assert f"| {other} | 500,000 | queued (abc1234) | – | – | – | – |" in gone.split("\n")


def test_paper_recover_rebuilds_the_population_from_the_export_exactly(finished_run, tmp_path):
    """The packaging was cut off after the export and the run directory is gone: the population
    rebuilt from policy.onnx evaluates and sweeps to the very returns the trained one gave."""
    runs, out, name = finished_run
    results, new_runs = tmp_path / "results", tmp_path / "runs"
    shutil.copytree(out / name, results / name)
    (results / name / "eval.json").unlink()
    (results / name / "report.html").unlink()
    os.utime(results / name / "metrics.jsonl", (0, 0))  # as a fresh checkout dates it: not the run's end
    aac = (runs / f".code-{name}").read_text().strip()
    recover = [sys.executable, str(BENCH / "paper_recover.py"), name, "--results", str(results)]
    r = subprocess.run(recover[:3] + ["--results", "results", "--runs", "runs"], cwd=tmp_path,  # as typed: relative
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert not (new_runs / name / "checkpoint.pt").exists() and (new_runs / name / "final.pt").exists()
    card = json.loads((results / name / "policy.json").read_text())
    created = datetime.strptime(card["created"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
    # the run's end for paper_log.py: the export's time, not the copied file's (a checkout's)
    assert (new_runs / name / "metrics.jsonl").stat().st_mtime == created
    (new_runs / f".code-{name}").write_text(aac + "\n")
    r = subprocess.run([sys.executable, str(BENCH / "paper_results.py"), name, "--runs", str(new_runs), "--out",
                        str(results), "--episodes", "3", "--sweep-episodes", "2"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    before, after = (json.loads((d / name / "eval.json").read_text()) for d in (out, results))
    assert after["recovered_from"].endswith(f"{name}/policy.onnx")
    for what in ("best", "ensemble"):
        assert after[what] == before[what]  # same members, same k, same fresh seeds: the same returns
    check = recover + ["--check", str(new_runs / name / "sweep-k.before.json")]
    r = subprocess.run(check, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "agree exactly" in r.stdout, r.stdout + r.stderr  # same machine: bit for bit
    # a wrong recovery is caught: one changed return in the kept sweep
    sweep = json.loads((new_runs / name / "sweep-k.before.json").read_text())
    sweep["policies"][0]["results"][0]["mean"] = sweep["policies"][0]["results"][0]["mean"] * 1.01 + 1.0
    (tmp_path / "bad.json").write_text(json.dumps(sweep))
    r = subprocess.run(recover + ["--check", str(tmp_path / "bad.json")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "sweeps differ" in r.stderr
    # packaged now: a second recovery refuses
    r = subprocess.run(recover + ["--runs", str(tmp_path / "elsewhere")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "packaged already" in r.stderr


def test_paper_results_adds_returns_to_an_old_package_from_its_export_when_the_run_is_gone(finished_run, tmp_path):
    runs, out, name = finished_run
    results = tmp_path / "results"
    shutil.copytree(out / name, results / name)
    ev = json.loads((results / name / "eval.json").read_text())
    kept = {p: ev[p].pop("returns") for p in ("best", "ensemble")}  # as packaged before it kept them
    (results / name / "eval.json").write_text(json.dumps(ev))
    add = [sys.executable, str(BENCH / "paper_results.py"), name, "--out", str(results), "--add-returns"]
    r = subprocess.run(add + ["--runs", str(tmp_path / "fresh-clone")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "returns added for best, ensemble" in r.stdout, r.stderr
    back = json.loads((results / name / "eval.json").read_text())
    assert {p: back[p]["returns"] for p in kept} == kept  # the rebuilt population: the very same episodes
    assert "policy.onnx" in back["returns_from"]["source"] and back["returns_from"]["mean_rel_diff"] == 0.0
    assert not (tmp_path / "fresh-clone").exists()  # rebuilt in a scratch folder, not in the runs root
    r = subprocess.run(add + ["--runs", str(runs)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "has its returns already" in r.stdout, r.stderr


def test_ablation_table_packages_a_finished_run_and_reads_it_on_a_new_machine(finished_run, tmp_path):
    runs, out, name = finished_run
    table = [sys.executable, str(BENCH / "ablation_table.py"), "--results", str(tmp_path / "abl")]
    r = subprocess.run(table + ["--runs", str(runs), "--package", name, "--episodes", "3"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ev = json.loads((tmp_path / "abl" / name / "eval.json").read_text())
    assert ev["best"]["episodes"] == 3 and ev["eval_seeds"] == 2**31 and len(ev["commit"]) == 40
    again = subprocess.run(ev["commands"]["best"].split() + ["--json"], capture_output=True, text=True, cwd=ROOT,
                           timeout=120)
    assert again.returncode == 0 and json.loads(again.stdout)["mean"] == pytest.approx(ev["best"]["mean"])
    # runs/ablations gone (a fresh clone): the row comes from the packaged folder
    r = subprocess.run(table + ["--runs", str(tmp_path / "gone")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    row = next(ln for ln in r.stdout.splitlines() if ln.startswith(f"| {name} |"))
    metrics = [json.loads(x) for x in (runs / name / "metrics.jsonl").read_text().splitlines()]
    assert f"| finished | {len(metrics)} |" in row
    assert f"{ev['best']['mean']:.1f} ± {ev['best']['std']:.1f} (3 episodes, k {ev['best']['k']})" in row


def test_ablation_table_keeps_returns_adds_them_to_old_packages_and_pairs_runs_on_their_seeds(finished_run, tmp_path):
    runs, out, name = finished_run
    abl = tmp_path / "abl"
    table = [sys.executable, str(BENCH / "ablation_table.py"), "--runs", str(runs), "--results", str(abl)]
    r = subprocess.run(table + ["--package", name, "--episodes", "3"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ev = json.loads((abl / name / "eval.json").read_text())
    for p in ("best", "ensemble"):  # the per-episode returns the summary came from
        assert len(ev[p]["returns"]) == 3 and sum(ev[p]["returns"]) / 3 == pytest.approx(ev[p]["mean"])
    # an eval.json packaged before returns were kept: its own commands give them back, checked on the mean
    kept = {p: ev[p].pop("returns") for p in ("best", "ensemble")}
    (abl / name / "eval.json").write_text(json.dumps(ev))
    r = subprocess.run(table + ["--add-returns", name], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "returns added for best, ensemble" in r.stdout, r.stderr
    back = json.loads((abl / name / "eval.json").read_text())
    assert {p: back[p]["returns"] for p in kept} == kept
    ev["best"]["mean"] += 1.0  # a record the commands no longer reproduce: refused, nothing written
    (abl / name / "eval.json").write_text(json.dumps(ev))
    r = subprocess.run(table + ["--add-returns", name], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "not the same evaluation" in r.stderr
    assert "returns" not in json.loads((abl / name / "eval.json").read_text())["best"]

    ablation_table = bench("ablation_table")
    ref = {"eval_seeds": 2**31, "best": {"returns": [10.0, 20.0, 30.0]}, "ensemble": {"returns": [1.0, 2.0, 3.0]}}
    other = {"eval_seeds": 2**31, "best": {"returns": [11.0, 22.0, 30.0]}, "ensemble": {"returns": [1.0, 2.0, 3.0]}}
    m, se = ablation_table.paired(other, ref, "best")  # differences 1, 2, 0
    assert m == pytest.approx(1.0) and se == pytest.approx(1 / 3 ** 0.5)
    assert ablation_table.paired(other, ref, "ensemble") == (0.0, 0.0)
    assert ablation_table.paired({**other, "eval_seeds": 0}, ref, "best") is None  # other seeds: no pairing
    assert ablation_table.paired(other, {**ref, "best": {}}, "best") is None  # packaged without returns
    cell = ablation_table._paired_cell({"reference": "inventory-paper", "best": (m, se), "ensemble": (-2.5, 0.093)})
    assert cell == "+1.00 ± 0.58, -2.500 ± 0.093 vs inventory-paper"


def test_paper_table_pairs_each_aac_run_with_its_sac_run_on_the_shared_seeds(tmp_path):
    paper_table = bench("paper_table")
    def put(name, best, ens, seeds=2**31):
        (tmp_path / name).mkdir()
        (tmp_path / name / "eval.json").write_text(json.dumps(
            {"eval_seeds": seeds, "best": {"returns": best, "episodes": len(best)}, "ensemble": {"returns": ens}}))
    put("ib70-sac-100k", [-190_000.0, -180_000.0, -185_000.0], [-190_000.0, -180_000.0, -185_000.0])
    put("ib70-aac-100k", [-192_000.0, -183_000.0, -186_000.0], [-190_000.0, -180_000.0, -185_000.0])
    put("inventory-sac-500k", [380.0, 390.0], [380.0, 390.0])
    put("inventory-aac-500k", [400.0, 410.0], [400.0, 410.0], seeds=0)  # evaluated on other seeds: no pairing
    lines = {ln.split(" − ")[0]: ln for ln in paper_table.paired_lines(tmp_path)}
    # differences -2000, -3000, -1000 (×1e-3: -2 ± 0.58); the ensembles' are all 0
    assert lines["ib70-aac-100k"] == ("ib70-aac-100k − ib70-sac-100k, paired over 3 fresh episodes (×1e-3): "
                                      "best member -2 ± 0.58, ensemble +0 ± 0")
    assert "--add-returns" in lines["inventory-aac-500k"]
    assert lines["newsvendor-aac-500k"].endswith("newsvendor-sac-500k and newsvendor-aac-500k not packaged yet")
    assert lines["ib70-aac-300k"].endswith("ib70-sac-300k and ib70-aac-300k not packaged yet")  # the budget check
    # any two packaged runs, in the first one's scale (an IB name: ×1e-3), from the command line too
    put("ib70-sac-300k", [-189_000.0, -181_000.0, -184_000.0], [-189_000.0, -181_000.0, -184_000.0])
    want = ("ib70-sac-300k − ib70-sac-100k, paired over 3 fresh episodes (×1e-3): best member +0.3333 ± 0.67, "
            "ensemble +0.3333 ± 0.67")  # differences +1000, -1000, +1000: se sqrt(4/9)
    assert paper_table.pair_line("ib70-sac-300k", "ib70-sac-100k", tmp_path) == want
    r = subprocess.run([sys.executable, str(BENCH / "paper_table.py"), "--pair", "ib70-sac-300k", "ib70-sac-100k",
                        "--results", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == want, r.stderr


def test_ablation_table_shortens_a_long_runs_fitness_to_its_mean_and_last_epochs():
    _fitness_cell = bench("ablation_table")._fitness_cell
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


FAKE_PY = """#!/usr/bin/env bash
# stands in for the pinned python running paper_results.py: records its arguments, writes eval.json
echo "py $*" >> "$FAKE_CALLS"
[ -n "${FAKE_PKG_FAIL:-}" ] && exit 4
name=$2; out=""; prev=""
for a in "$@"; do [ "$prev" = --out ] && out=$a; prev=$a; done
mkdir -p "$out/$name"; echo '{}' > "$out/$name/eval.json"
"""


def _packaged(tmp_path, name, pkg_fail=False, extra_env=None):
    _one(tmp_path, "warm-up-the-fake", "--domain", "x", root="other")  # writes the fake aac
    py = tmp_path / "python"
    py.write_text(FAKE_PY)
    py.chmod(0o755)
    env = {**os.environ, "AAC": str(tmp_path / "aac"), "FAKE_CALLS": str(tmp_path / "calls.txt"),
           "FAKE_PKG_FAIL": "1" if pkg_fail else "", "R": str(tmp_path / "root"), "OUT": str(tmp_path / "res"),
           "CHECK_PY": sys.executable, **(extra_env or {})}
    script = (f'. "{BENCH}/resumable.sh"; hold "$R"; bad=0; after_packaging() {{ echo "after_packaging $1"; }}; '
              f'packaged "$R" "$OUT" {name} --episodes 10 -- --domain x --steps 9; echo "after bad=$bad"')
    return subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True, timeout=60)


def test_packaged_trains_packages_once_and_a_failed_packaging_goes_on(tmp_path):
    r = _packaged(tmp_path, "a")
    assert r.returncode == 0, r.stderr
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert calls[-2] == f"train --domain x --steps 9 --set checkpoint_seconds=300 --run-dir {tmp_path}/root/a -q"
    assert calls[-1] == f"py benchmarks/paper_results.py a --runs {tmp_path}/root --out {tmp_path}/res --episodes 10"
    assert "after_packaging a" in r.stdout and "a: packaged in" in r.stdout and "after bad=0" in r.stdout
    n = len(calls)
    r = _packaged(tmp_path, "a")
    assert "a: packaged already" in r.stdout and len((tmp_path / "calls.txt").read_text().splitlines()) == n
    r = _packaged(tmp_path, "b", pkg_fail=True)
    assert "b: packaging failed" in r.stdout and "after_packaging b" not in r.stdout
    assert r.stdout.rstrip().endswith("after bad=1")  # the script goes on to its next run, remembering the failure


def test_packaged_with_remake_trains_a_lost_run_again_and_says_whether_it_is_the_packages(tmp_path):
    """A fresh clone has the committed package but not the run a 500k row goes on from: with REMAKE
    set the run is trained again (not packaged again) and compared with the package, epoch by epoch."""
    calls = tmp_path / "calls.txt"
    line = lambda fit: json.dumps({"epoch": 1, "steps": 9, "fitness": fit, "wall_time": 3.0})
    assert _packaged(tmp_path, "a").returncode == 0  # trained and packaged
    (tmp_path / "res" / "a" / "metrics.jsonl").write_text(line([1.0, 2.0]) + "\n")
    shutil.rmtree(tmp_path / "root" / "a")  # a fresh clone
    n = len(calls.read_text().splitlines())
    r = _packaged(tmp_path, "a")  # without REMAKE: left alone
    assert "a: packaged already" in r.stdout and len(calls.read_text().splitlines()) == n
    r = _packaged(tmp_path, "a", extra_env={"REMAKE": "1", "FAKE_METRICS": line([1.0, 2.0])})
    assert r.returncode == 0, r.stderr
    lines = calls.read_text().splitlines()
    assert len(lines) == n + 1 and lines[-1].startswith("train --domain x --steps 9")  # trained, not packaged
    assert "a: trained again, the same fitness at all 1 epochs as its package" in r.stdout
    assert "after bad=0" in r.stdout
    r = _packaged(tmp_path, "a", extra_env={"REMAKE": "1"})  # its run is here now: nothing to do
    assert "a: packaged already" in r.stdout and len(calls.read_text().splitlines()) == n + 1
    shutil.rmtree(tmp_path / "root" / "a")
    r = _packaged(tmp_path, "a", extra_env={"REMAKE": "1", "FAKE_METRICS": line([1.0, 2.5])})
    assert "a: trained again, NOT the package's run: fitness differs from epoch 1 on" in r.stdout


def _extended(tmp_path, fail=False):
    _one(tmp_path, "warm-up-the-fake", "--domain", "x", root="other")  # writes the fake aac
    py = tmp_path / "python"
    py.write_text(FAKE_PY)
    py.chmod(0o755)
    env = {**os.environ, "FAKE_CALLS": str(tmp_path / "calls.txt"), "FAKE_FAIL": "1" if fail else "",
           "R": str(tmp_path / "root"), "OUT": str(tmp_path / "res"), "AAC": str(tmp_path / "aac")}
    script = (f'. "{BENCH}/resumable.sh"; hold "$R"; bad=0; '
              f'extended "$R" "$OUT" long short 50 "$AAC" --episodes 10; echo "after bad=$bad"')
    return subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True, timeout=60)


def test_extended_trains_a_copy_of_a_finished_run_on_then_packages_it_once(tmp_path):
    """`extended` (the 500k rows: a finished 100k run trained on): it waits for the run it extends,
    trains a copy on with --resume DIR --steps N (the original untouched), resumes it like any run
    after a stop (even with the original gone), packages it, and leaves it alone once packaged."""
    root, calls = tmp_path / "root", tmp_path / "calls.txt"
    r = _extended(tmp_path)
    assert r.returncode == 0 and "long: waits for short to finish" in r.stdout, r.stdout + r.stderr
    _one(tmp_path, "short", "--domain", "x")
    (root / "short" / "config.yaml").write_text("total_steps: 9\n")
    r = _extended(tmp_path, fail=True)  # cut in its first training: the copy says stopped, not finished
    assert r.returncode == 1 and "long: stopped" in r.stdout
    assert json.loads((root / "long" / "run.json").read_text())["status"] == "stopped"
    shutil.move(root / "short", tmp_path / "short-away")  # a copy begun goes on without its source
    r = _extended(tmp_path)
    shutil.move(tmp_path / "short-away", root / "short")
    assert r.returncode == 0, r.stderr
    assert "waits" not in r.stdout
    lines = calls.read_text().splitlines()
    assert lines[-2] == f"train --resume {root}/long --steps 50 -q"
    assert lines[-1] == f"py benchmarks/paper_results.py long --runs {root} --out {tmp_path}/res --episodes 10"
    assert (root / "short" / "config.yaml").read_text() == "total_steps: 9\n"
    assert (root / ".code-long").read_text().strip() == str(tmp_path / "aac")
    assert (root / ".history-long").read_text().splitlines()[1].endswith(": steps 9-50 (aac train --resume --steps 50)")
    assert (root / ".history-long").read_text().splitlines()[0].endswith(": steps 0-9 (short)")
    assert "after bad=0" in r.stdout
    n = len(calls.read_text().splitlines())
    r = _extended(tmp_path)
    assert "long: packaged already" in r.stdout and len(calls.read_text().splitlines()) == n


def test_anchor_table_pairs_lot_sizing_rows_against_the_tuned_s_S_and_has_no_gap_without_a_bound(tmp_path):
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
    table = [sys.executable, str(BENCH / "anchor_table.py"), "--runs", str(tmp_path / "runs"), "--results", str(results)]
    r = subprocess.run(table, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in r.stdout.splitlines() if "lot-sizing-" in line}
    se = 0.5 / math.sqrt(100) * math.sqrt(100 / 99)  # differences ±0.5 around the shift: sample s.e.
    anchored = rows["lot-sizing-anchored-100k-s0"]
    assert anchored[3] == f"+2.00 ± {se:.2f}" and anchored[4] == "– (no bound)"
    assert anchored[8] == f"+2.00 ± {se:.2f}"  # best − its anchor: the same (s,S)
    none = rows["lot-sizing-none-100k-s0"]
    assert none[3] == f"-1.00 ± {se:.2f}" and none[8] == "–"
    assert f"lot-sizing (×1): tuned (s,S) {sum(ref) / 100:.2f} over the same 100 fresh episodes\n" in r.stdout
    assert "best − tuned heuristic" in r.stdout.splitlines()[0]
    (results / "lot-sizing-anchored-100k-s0" / "config.yaml").write_text(yaml.safe_dump({"anchor_params": {"s": 1, "S": 2}}))
    r = subprocess.run(table, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "lot-sizing-anchored-100k-s0: anchored at (s,S) {" in r.stderr
    assert "not the reference's {'s': 40.5, 'S': 150.25}" in r.stderr


def test_anchor_table_lists_the_runs_the_queue_trains_once_each_in_its_order(tmp_path):
    """anchor_table.py's rows are benchmarks/anchor_runs.sh's runs: the script run with its run
    functions replaced by ones that print the run's name (nothing trained, pinned or installed)."""
    script = (BENCH / "anchor_runs.sh").read_text()
    source = ". benchmarks/resumable.sh\n"
    assert source in script
    stubs = ('pin() { return 0; }; hold() { :; }\n'
             'packaged() { echo "$3"; }; extended() { echo "$3"; echo "$3 <- $4" >> "$EXTENDED"; }\n')
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "anchor_runs.sh").write_text(script.replace(source, stubs))
    fake = tmp_path / "bin"
    fake.mkdir()
    for tool in ("aac", "python"):  # the pinned venv's python: "import aac_lotsizing" succeeds
        (fake / tool).write_text("#!/bin/sh\nexit 0\n")
        (fake / tool).chmod(0o755)
    runs, results, extended = tmp_path / "runs" / "anchor", tmp_path / "res", tmp_path / "extended.txt"
    env = {**os.environ, "AAC": str(fake / "aac"), "AAC_SESSION21": str(fake / "aac"),
           "AAC_HORIZON": str(fake / "aac"), "AAC_EXTEND": str(fake / "aac"),
           "ANCHOR_RUNS": str(runs), "ANCHOR_RESULTS": str(results), "EXTENDED": str(extended)}
    anchor_table = bench("anchor_table")
    stopped = "newsvendor-anchored-100k-s0"  # the first configuration: in the table, not the queue

    def queued_and_rows():
        extended.unlink(missing_ok=True)
        r = subprocess.run(["bash", str(tmp_path / "benchmarks" / "anchor_runs.sh")], capture_output=True,
                           text=True, env=env, timeout=60)
        assert r.returncode == 0, r.stderr
        seeds = {d: anchor_table.seed_500k(d, c, runs, results) for d, c in anchor_table.BAR.items()}
        rows = [anchor_table.run_name(*n) for n in anchor_table.names(seeds)]
        assert len(rows) == len(set(rows))
        for line in extended.read_text().splitlines():  # each 500k row goes on from its own seed's run
            row, source = line.split(" <- ")
            assert source == row.replace("-500k-", "-100k-"), line
        return r.stdout.split(), [n for n in rows if n != stopped]

    # a fresh clone: no run here, so seed 0's 100k runs are trained again (REMAKE names them twice)
    printed, rows = queued_and_rows()
    assert list(dict.fromkeys(printed)) == rows
    assert printed.count("newsvendor-fractile-100k-s0") == 2 and "inventory-horizon-500k-s0" in rows
    # the 100k runs kept: the 500k rows go on from a finished 100k run here (the lowest seed), or stay
    # with the seed of a 500k row begun; nothing is trained again
    for name, status in (("newsvendor-fractile-100k-s0", "finished"), ("newsvendor-fractile-100k-s2", "finished"),
                         ("inventory-horizon-100k-s0", "running"), ("inventory-horizon-100k-s1", "finished"),
                         ("inventory-horizon-100k-s2", "finished")):
        (runs / name).mkdir(parents=True)
        (runs / name / "run.json").write_text(json.dumps({"status": status}))
    (runs / "newsvendor-fractile-500k-s2").mkdir()
    printed, rows = queued_and_rows()
    assert printed == rows
    assert "newsvendor-fractile-500k-s2" in rows and "inventory-horizon-500k-s1" in rows
    # a packaged 500k row keeps its seed, though a lower seed's 100k run is here
    (results / "inventory-horizon-500k-s2").mkdir(parents=True)
    (results / "inventory-horizon-500k-s2" / "eval.json").write_text("{}")
    printed, rows = queued_and_rows()
    assert printed == rows and "inventory-horizon-500k-s2" in rows


def test_anchor_table_says_whether_issue_42s_bar_is_met_seed_by_seed(tmp_path):
    """The bar under the table: a seed counts only when packaged and ahead of the tuned base-stock by
    2 s.e. (paired); the bar is met only when every seed of both domains, 100k and 500k, is."""
    anchor_table = bench("anchor_table")
    results = tmp_path / "res"
    results.mkdir()
    for d in ("newsvendor", "inventory"):
        shutil.copy(BENCH / "results" / "anchor" / f"oracle-{d}.json", results)
    refs = {d: anchor_table.reference(d, results) for d in ("newsvendor", "inventory")}

    def package(name, domain, shift):
        base = refs[domain][0]["returns"]
        rets = [b + shift + (1.0 if i % 2 else -1.0) for i, b in enumerate(base)]  # s.e. about 1/sqrt(n)
        (results / name).mkdir(exist_ok=True)
        (results / name / "eval.json").write_text(json.dumps(
            {"eval_seeds": 2**31, "best": {"mean": sum(rets) / len(rets), "returns": rets},
             "ensemble": {"mean": sum(rets) / len(rets), "returns": [r - shift for r in rets]}}))

    rows = anchor_table.names()
    for d, c in anchor_table.BAR.items():
        for s in (0, 1, 2):
            package(f"{d}-{c}-100k-s{s}", d, 1.0)
    lines = anchor_table.bar(rows, results, refs)
    assert "newsvendor fractile 100k: 3 of 3 seeds packaged; ahead of the tuned base-stock by >= 2 s.e.: " \
           "best member 3, ensemble 0" in lines
    assert lines[1].startswith("newsvendor fractile 500k: 0 of 1 seeds packaged")
    assert lines[-1].endswith("not yet")  # the 500k rows are missing
    for d, c in anchor_table.BAR.items():
        package(f"{d}-{c}-500k-s0", d, 1.0)
    assert anchor_table.bar(rows, results, refs)[-1].endswith(": met")
    package("inventory-horizon-100k-s1", "inventory", 0.1)  # 0.1 over, s.e. 0.1: not 2 s.e. ahead
    lines = anchor_table.bar(rows, results, refs)
    assert "inventory horizon 100k: 3 of 3 seeds packaged; ahead of the tuned base-stock by >= 2 s.e.: " \
           "best member 2, ensemble 0" in lines and lines[-1].endswith("not yet")


def test_anchor_table_pairs_each_ablation_against_its_own_anchor():
    """The residual-only ablation keeps its configuration's rule (fractile, horizon), so "best − its
    anchor" pairs it against that rule, not base-stock; the scaling-only one has no anchor."""
    anchor_table = bench("anchor_table")
    results = BENCH / "results" / "anchor"
    base = {"returns": [0.0] * 1000}
    for domain, rule in (("newsvendor", "newsvendor-fractile.json"), ("inventory", "inventory-base-stock-horizon.json")):
        got = anchor_table.anchor_returns(domain, "residual-only", results, base, results)
        assert got == json.loads((results / rule).read_text())["returns"]
        assert anchor_table.anchor_returns(domain, "scaling-only", results, base, results) is None
        assert anchor_table.anchor_returns(domain, "anchored2", results, base, results) is base["returns"]
