"""Faults: interrupts, NaN members, faulty envs, determinism, the memory guard."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tiny_cli import faulty_env, tiny_train

import aactool
from aactool import rundir as ckpt
from aactool.api import build_config
from aactool.errors import ConfigError, EnvFault
from aactool.trainer import Callbacks, Trainer, write_config

HERE = Path(__file__).parent
BASE = {"population": 3, "total_steps": 3 * 40, "epoch_steps": 20, "warmup_steps": 60, "hidden": 16,
        "eval_episodes": 1, "batch_size": 16, "k_max": 2, "device": "cpu", "seed": 1,
        "search_space": {"c": {"max": 1}, "a": {"max": 1}}}


def make(tmp_path, domain, cb=None, **over):
    sys.path.insert(0, str(HERE))
    cfg, dom = build_config([{**BASE, "domain": domain, **over}])
    run_dir = tmp_path / "run"
    run_dir.mkdir(exist_ok=True)
    write_config(run_dir, cfg)
    ckpt.write_run_json(run_dir, domain=cfg.domain, status="running")
    return Trainer(cfg, dom, run_dir, cb)


@pytest.mark.parametrize("factory, what", [
    ("raises", "raised at step .*RuntimeError: simulator crashed"),
    ("nan_obs", "non-finite observation at step"),
    ("nan_reward", "non-finite reward at step"),
    ("bad_shape", r"observation of shape \(6,\)"),
])
def test_faulty_env_names_domain_member_step(tmp_path, factory, what):
    t = make(tmp_path, f"faulty_envs:{factory}", total_steps=3 * 200)
    with pytest.raises(EnvFault, match=f"domain 'faulty_envs:{factory}': member \\d's env .*{what}"):
        t.run()
    # the epoch before the fault was checkpointed and is loadable
    st = ckpt.load_state(tmp_path / "run" / ckpt.CHECKPOINT, "checkpoint")
    assert st["epoch"] >= 1


def test_nan_member_is_replaced_and_run_continues(tmp_path):
    messages = []
    holder = {}

    def on_step(p):
        if p.steps == 3 * 25:  # inside epoch 2
            with torch.no_grad():
                holder["t"].members.learner.actor[1].fill_(float("nan"))

    t = make(tmp_path, "faulty_envs:ok", Callbacks(on_step=on_step, on_message=messages.append),
             total_steps=3 * 60)
    holder["t"] = t
    t.run()
    rows = [json.loads(x) for x in (tmp_path / "run" / ckpt.METRICS).read_text().splitlines()]
    assert rows[1]["diverged"] == [1] and rows[1]["fitness"][1] is None
    assert any(d["dst"] == 1 for d in rows[1]["lineage"])  # replaced by an elite copy
    assert rows[2]["diverged"] == []
    assert torch.isfinite(t.members.learner.actor).all()
    assert any("member 1 diverged" in m for m in messages)
    # the shared buffer was never poisoned
    assert torch.isfinite(t.members.buffer.action[: t.members.buffer.size]).all()


def test_all_members_diverged_is_a_clear_error(tmp_path):
    from aactool.errors import DivergenceError
    holder = {}

    def on_step(p):
        if p.steps == 3 * 25:
            with torch.no_grad():
                holder["t"].members.learner.actor.fill_(float("nan"))

    t = make(tmp_path, "faulty_envs:ok", Callbacks(on_step=on_step), total_steps=3 * 60)
    holder["t"] = t
    with pytest.raises(DivergenceError, match="every member diverged"):
        t.run()
    assert ckpt.load_state(tmp_path / "run" / ckpt.CHECKPOINT, "checkpoint")["epoch"] == 1


def test_same_seed_same_metrics(tmp_path):
    def metrics(sub):
        d = tmp_path / sub
        d.mkdir()
        t = make(d, "faulty_envs:ok")
        t.run()
        rows = [json.loads(x) for x in (d / "run" / ckpt.METRICS).read_text().splitlines()]
        return [{k: v for k, v in r.items() if k not in ("wall_time", "epoch_seconds")} for r in rows]
    assert metrics("a") == metrics("b")


def test_buffer_memory_guard(tmp_path):
    with pytest.raises(ConfigError, match="buffer_size .* GiB"):
        make(tmp_path, "faulty_envs:ok", buffer_size=10**12)


def _checkpoint_epoch(run_dir) -> int:
    """The epoch of the run's checkpoint, -1 while there is none (written atomically: never torn)."""
    try:
        return int(ckpt.load_state(run_dir / ckpt.CHECKPOINT, "checkpoint")["epoch"])
    except Exception:
        return -1


def test_sigint_checkpoints_and_resume_finishes(tmp_path):
    env = faulty_env()
    run_dir = tmp_path / "run"
    cmd = tiny_train("faulty_envs:ok", str(run_dir), steps=3 * 2000)
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    # the first checkpoint is the warm-up's (epoch 0); wait for an epoch's, however loaded the machine
    while _checkpoint_epoch(run_dir) < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    assert "resume with `aac train --resume" in err and "Traceback" not in err
    assert "SIGINT: stopping at the next training step" in err  # said when the signal came, not only at the stop
    st = ckpt.load_state(run_dir / ckpt.CHECKPOINT, "checkpoint")
    assert st["epoch"] >= 1
    assert json.loads((run_dir / "run.json").read_text())["status"] == "interrupted"
    # resume runs (we stop it again quickly: the point is that it loads and continues)
    proc = subprocess.Popen([sys.executable, "-m", "aactool.cli", "train", "--resume", str(run_dir), "--quiet"],
                            env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = st["epoch"]
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if ckpt.load_state(run_dir / ckpt.CHECKPOINT, "checkpoint")["epoch"] > first:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    assert ckpt.load_state(run_dir / ckpt.CHECKPOINT, "checkpoint")["epoch"] > first


def test_a_run_that_fails_before_its_first_checkpoint_leaves_its_run_dir_free(tmp_path):
    """What a user types: a command that fails (a buffer this machine cannot hold; a simulator
    that crashes in warm-up), then the corrected command with the same relative --run-dir. The
    second must train, not answer that the directory already holds a run it cannot resume."""
    env = faulty_env()

    def aac(cmd):
        return subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)

    out = aac(tiny_train("faulty_envs:ok", "r", "--set", f"buffer_size={10**12}"))
    assert out.returncode != 0 and "GiB" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "r" / ckpt.RUN_JSON).exists()  # the members are built before the run dir is claimed
    out = aac(tiny_train("faulty_envs:raises_in_warmup", "r"))
    assert out.returncode != 0 and "simulator crashed" in out.stderr, out.stderr
    assert json.loads((tmp_path / "r" / ckpt.RUN_JSON).read_text())["status"] == "failed"
    assert not (tmp_path / "r" / ckpt.CHECKPOINT).exists()
    for cmd in (["train", "--resume", "r"], ["eval", "r"]):  # what a user tries next: one line saying what to do
        out = aac([sys.executable, "-m", "aactool.cli", *cmd])
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert "ended (failed) before its first checkpoint" in out.stderr and "command that started it again" in out.stderr
    out = aac(tiny_train("faulty_envs:ok", "r"))
    assert out.returncode == 0, out.stderr
    info = json.loads((tmp_path / "r" / ckpt.RUN_JSON).read_text())
    assert info["status"] == "finished" and info["domain"] == "faulty_envs:ok"
    # the readers' default run is runs/latest, wherever --run-dir put the run
    assert (tmp_path / "runs" / "latest").resolve() == (tmp_path / "r").resolve()
    assert not (tmp_path / "latest").exists()
    assert len(ckpt.read_metrics(tmp_path / "r")) == 2
    out = aac(tiny_train("faulty_envs:ok", "r"))  # a run with a checkpoint is never replaced
    assert out.returncode != 0 and "already holds a run" in out.stderr


def test_an_interrupted_seed_group_resumes_where_it_stopped(tmp_path):
    """`aac train --seeds 3`, Ctrl-C in the second seed, then `aac train --resume GROUP`: the
    first seed is skipped, the second resumes from its checkpoint, the third starts."""
    env = faulty_env()
    group = tmp_path / "g"
    cmd = tiny_train("faulty_envs:ok", "g", "--seeds", "3")
    cmd[cmd.index("--steps") + 1] = str(3 * 20 * 8)
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while not (group / "seed-1" / ckpt.CHECKPOINT).exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    assert "resume the group with `aac train --resume g`" in err
    assert (tmp_path / "runs" / "latest").resolve() == group.resolve()  # the group, from its start
    assert not (group / "latest").exists()
    assert json.loads((group / ckpt.RUN_JSON).read_text())["status"] == "running"
    assert json.loads((group / "seed-1" / ckpt.RUN_JSON).read_text())["status"] == "interrupted"
    assert not (group / "seed-2").exists()
    seed0 = (group / "seed-0" / ckpt.METRICS).read_text()
    for reader, msg in ((["eval", "g"], "has not trained seed-2 yet"), (["sweep-k", "g"], "is a seed group of 3 runs")):
        # (the group is incomplete here; a complete group's one-run flags are checked after the resume)
        out = subprocess.run([sys.executable, "-m", "aactool.cli", *reader], env=env, cwd=tmp_path, capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and msg in out.stderr, out.stderr

    def resume():
        return subprocess.run([sys.executable, "-m", "aactool.cli", "train", "--resume", "g", "--quiet"], env=env,
                              cwd=tmp_path, capture_output=True, text=True, timeout=300)
    out = resume()
    assert out.returncode == 0, out.stderr
    assert "seed-0: finished, skipped" in out.stdout
    assert (group / "seed-0" / ckpt.METRICS).read_text() == seed0  # not trained again
    for name, seed in (("seed-1", 1), ("seed-2", 2)):
        rows = ckpt.read_metrics(group / name)
        assert [r["epoch"] for r in rows] == list(range(1, 9)), name
        assert aactool.load_run(group / name).config.seed == seed
    assert json.loads((group / ckpt.RUN_JSON).read_text())["status"] == "finished"
    out = subprocess.run([sys.executable, "-m", "aactool.cli", "eval", "g", "--trajectory", "t.csv"], env=env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "--trajectory reads one run" in out.stderr and not (tmp_path / "t.csv").exists()
    out = resume()  # all finished: nothing trains
    assert out.returncode == 0 and out.stdout.count("finished, skipped") == 3, out.stdout
    out = subprocess.run([sys.executable, "-m", "aactool.cli", "train", "--resume", "g", "--steps", "900"], env=env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "/g/seed-N --steps 900` for each seed" in out.stderr
    other = list(cmd)
    other[other.index("--steps") + 1] = str(3 * 20 * 9)  # the start command with other settings: refused
    out = subprocess.run(other, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "was started with total_steps = 480, this command has 540" in out.stderr, out.stderr
    for f in (ckpt.CHECKPOINT, ckpt.FINAL, ckpt.METRICS):  # seed-2 as a kill in its warm-up leaves it
        (group / "seed-2" / f).unlink()
    ckpt.write_run_json(group / "seed-2", status="running")
    out = resume()
    assert out.returncode == 0, out.stderr
    assert [r["epoch"] for r in ckpt.read_metrics(group / "seed-2")] == list(range(1, 9))
    (group / ckpt.SEEDS).unlink()  # a group made before the plan file: one line saying what to do
    out = resume()
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "--resume " in out.stderr and "/g/seed-N`" in out.stderr


def test_a_run_dir_still_in_its_warm_up_is_not_taken(tmp_path):
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    cfg, _ = build_config([{**BASE, "domain": "faulty_envs:ok"}])
    write_config(run_dir, cfg)  # what the runner writes before the warm-up
    ckpt.write_run_json(run_dir, domain="faulty_envs:ok", status="running")
    from aactool.errors import RunDirError
    from aactool.runner import run_trainer
    with pytest.raises(RunDirError, match="written no checkpoint yet"):
        run_trainer(cfg, run_dir, resume=False)
    for read in (aactool.resume, ckpt.load_population):
        with pytest.raises(RunDirError, match="written no checkpoint yet .status running"):
            read(run_dir)


def test_which_run_dirs_a_fresh_run_may_take(tmp_path):
    """Only a run that ended before its first checkpoint is replaced; a run with a checkpoint or
    only a final.pt (its checkpoint deleted to save disk), a seed group, and a run still in its
    warm-up are refused, and nothing in them is touched."""
    from aactool.errors import RunDirError

    def run_dir(name, status, *files, **fields):
        d = tmp_path / name
        d.mkdir()
        ckpt.write_run_json(d, status=status, **fields)
        (d / ckpt.METRICS).write_text("")
        for f in files:
            (d / f).write_bytes(b"x")
        return d
    for d, msg in ((run_dir("ckpt", "finished", ckpt.CHECKPOINT, ckpt.FINAL), "already holds a run"),
                   (run_dir("final-only", "finished", ckpt.FINAL), "already holds a run"),
                   (run_dir("group", "finished", kind="seed-group", runs=["seed-0"]), "holds a seed group"),
                   (run_dir("warming", "running"), "written no checkpoint yet")):
        before = sorted(p.name for p in d.iterdir())
        with pytest.raises(RunDirError, match=msg):
            ckpt.check_free(d)
        assert sorted(p.name for p in d.iterdir()) == before
    for status in ("failed", "interrupted"):
        d = run_dir(status, status)
        ckpt.check_free(d)  # free: nothing to resume
        with pytest.raises(RunDirError, match=f"ended .{status}. before its first checkpoint"):
            ckpt.check_started(d, ckpt.read_run_json(d))


def test_a_run_being_trained_is_not_resumed_twice_and_a_killed_warm_up_is_free(tmp_path):
    from aactool.errors import RunDirError
    env = faulty_env()
    cmd = tiny_train("faulty_envs:ok", "r")
    cmd[cmd.index("--steps") + 1] = str(3 * 20 * 1000)
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "r" / ckpt.CHECKPOINT).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(RunDirError, match=f"is being trained by process {proc.pid} on this machine"):
            aactool.resume(tmp_path / "r")  # a second trainer would overwrite the first one's checkpoints
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=120)
    assert ckpt.read_run_json(tmp_path / "r")["status"] == "interrupted"
    # a run whose process died in its warm-up (SIGKILL, OOM): its pid is gone, so it is free
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / "w").mkdir()
    ckpt.write_run_json(tmp_path / "w", status="running", **{**ckpt.owner_fields(), "pid": dead.pid})
    with pytest.raises(RunDirError, match="ended .its process was killed. before its first checkpoint"):
        ckpt.check_started(tmp_path / "w", ckpt.read_run_json(tmp_path / "w"))
    ckpt.check_free(tmp_path / "w")


def test_a_seed_group_does_not_take_over_a_run(tmp_path):
    env = faulty_env()
    (tmp_path / "r").mkdir()
    ckpt.write_run_json(tmp_path / "r", status="finished", domain="faulty_envs:ok")
    out = subprocess.run(tiny_train("faulty_envs:ok", "r", "--seeds", "2"), env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "holds a single run, not a seed group" in out.stderr, out.stderr
    assert ckpt.read_run_json(tmp_path / "r").get("kind") is None and not (tmp_path / "r" / ckpt.SEEDS).exists()


def test_a_reshard_that_cannot_start_keeps_the_old_layout(tmp_path, monkeypatch):
    from aactool import runner
    sys.path.insert(0, str(HERE))
    run = aactool.train({**BASE, "domain": "faulty_envs:ok", "run_dir": str(tmp_path / "r")})
    before = (run.path / ckpt.CONFIG).read_text()

    def no_cluster(*a, **k):
        raise ConfigError("no Ray cluster at that address", "start one")
    monkeypatch.setattr(runner, "make_trainer", no_cluster)
    with pytest.raises(ConfigError, match="no Ray cluster"):
        aactool.resume(run.path, shards=2, ray_address="10.0.0.1:6379")
    assert (run.path / ckpt.CONFIG).read_text() == before  # a plain resume still runs in one process
    assert aactool.load_run(run.path).config.ray.get("shards", 1) == 1


def test_full_disk_is_clear_and_keeps_old_file(tmp_path, monkeypatch):
    import errno
    from aactool.rundir import DiskError, atomic_torch_save
    target = tmp_path / "checkpoint.pt"
    atomic_torch_save(target, {"format_version": 1, "v": 1})

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(DiskError, match="the disk is full; the files written before it are intact"):
        atomic_torch_save(target, {"format_version": 1, "v": 2})
    monkeypatch.undo()
    assert ckpt.load_state(target, "checkpoint")["v"] == 1
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # temp file cleaned up


def test_run_dir_errors(tmp_path):
    from aactool.errors import RunDirError
    with pytest.raises(RunDirError, match="no runs yet"):
        ckpt.resolve_run(None, tmp_path / "runs")
    with pytest.raises(RunDirError, match="does not exist"):
        ckpt.resolve_run(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunDirError, match="not a run directory"):
        ckpt.read_run_json(tmp_path / "empty")
    (tmp_path / "future").mkdir()
    (tmp_path / "future" / "run.json").write_text(json.dumps({"format_version": 99}))
    with pytest.raises(RunDirError, match="format version 99, newer"):
        ckpt.read_run_json(tmp_path / "future")
    with pytest.raises(RunDirError, match="incomplete: no checkpoint.pt"):
        ckpt.load_state(tmp_path / "future" / ckpt.CHECKPOINT, "checkpoint")
    torch.save({"format_version": 99}, tmp_path / "future" / ckpt.CHECKPOINT)
    with pytest.raises(RunDirError, match="newer"):
        ckpt.load_state(tmp_path / "future" / ckpt.CHECKPOINT, "checkpoint")
    (tmp_path / "afile").write_text("")
    for where in ("afile", "afile/sub"):  # --run-dir onto a file: one line, not FileExistsError
        with pytest.raises(RunDirError, match=f"--run-dir .*{where}: a file is in the way"):
            ckpt.make_run_dir(tmp_path / where)


def test_resume_cli_errors_are_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "aactool.cli", "train", "--resume", str(tmp_path / "missing")],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "does not exist" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_sigkill_loop_then_resume_to_the_end(tmp_path):
    """SIGKILL `aac train` at random moments (mid-step, mid-evaluation, mid-save), resume each
    time from what is on disk, and finish: the checkpoint is always loadable. With
    checkpoint_seconds 0.5 the checkpoints land inside epochs too, so a kill loses at most
    ~0.5 s of training plus the step in progress."""
    import random
    env = faulty_env()
    run_dir = tmp_path / "run"
    cmd = tiny_train("faulty_envs:ok", str(run_dir), steps=3 * 20 * 6, sets=(("checkpoint_seconds", 0.5),))
    rnd = random.Random(3)
    steps_seen = []
    epochs_seen = []
    for attempt in range(4):
        has_ckpt = (run_dir / ckpt.CHECKPOINT).exists()
        args = [sys.executable, "-m", "aactool.cli", "train", "--resume", str(run_dir), "--quiet"] if has_ckpt else cmd
        if not has_ckpt and run_dir.exists():
            import shutil
            shutil.rmtree(run_dir)  # killed before its first checkpoint: nothing to resume
        marker = run_dir / "run.json"  # written as the (re)started run begins: after the imports,
        before = marker.stat().st_mtime_ns if marker.exists() else None  # which took 4 s on one CPU
        proc = subprocess.Popen(args, env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline and \
                (marker.stat().st_mtime_ns if marker.exists() else None) == before:
            time.sleep(0.02)
        time.sleep(rnd.uniform(0.5, 3.0))
        proc.kill()
        proc.wait()
        if (run_dir / ckpt.CHECKPOINT).exists():
            st = ckpt.load_state(run_dir / ckpt.CHECKPOINT, "checkpoint")
            epochs_seen.append(st["epoch"])
            steps_seen.append(st["steps"])
    assert epochs_seen, "no checkpoint was ever written"
    assert epochs_seen == sorted(epochs_seen) and steps_seen == sorted(steps_seen)  # progress is never lost
    out = subprocess.run([sys.executable, "-m", "aactool.cli", "train", "--resume", str(run_dir), "--quiet"],
                         env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = [json.loads(x) for x in (run_dir / ckpt.METRICS).read_text().splitlines()]
    assert rows[-1]["epoch"] == 6 and rows[-1]["steps"] == 360
    assert [r["epoch"] for r in rows] == sorted({r["epoch"] for r in rows})  # no epoch recorded twice


def test_cli_resume_with_steps_trains_a_finished_run_on(tmp_path):
    """`aac train --resume RUN --steps N` on a finished run: it trains on to N steps and its config
    says N; any other flag beside --resume is still refused in one line."""
    env = faulty_env()
    out = subprocess.run(tiny_train("faulty_envs:ok", "r"), env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    more = [sys.executable, "-m", "aactool.cli", "train", "--resume", "r", "--steps", str(3 * 60), "--quiet"]
    out = subprocess.run(more, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "extended to 180 steps" in out.stdout + out.stderr
    rows = ckpt.read_metrics(tmp_path / "r")
    assert [r["epoch"] for r in rows] == [1, 2, 3] and rows[1]["lineage"] and rows[-1]["steps"] == 180
    assert aactool.load_run(tmp_path / "r").config.total_steps == 180
    out = subprocess.run(more[:-1] + ["--population", "4"], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2 and "but --steps N" in out.stderr and len(out.stderr.strip().splitlines()) == 1
