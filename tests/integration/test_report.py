"""``aac report``: one self-contained HTML file, rendered in a real headless Chromium (Debian's
package; ``make install`` installs it where apt-get runs as root)."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

import aactool
from aactool.report import build_report

TINY = {
    "domain": "gym:Pendulum-v1", "population": 4, "total_steps": 4 * 80, "epoch_steps": 20,
    "warmup_steps": 60, "hidden": 24, "eval_episodes": 1, "batch_size": 32, "k_max": 3, "elite_fraction": 0.25,
    "search_space": {"c": {"max": 2}, "a": {"max": 2}}, "device": "cpu", "seed": 5,
}
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
          "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("report")
    run = aactool.train({**TINY, "run_dir": str(root / "run")})
    return build_report(run.path, episodes=1)


def test_report_is_self_contained_with_every_section(report):
    text = report.read_text()
    for section in ("Run", "Config", "Search ranges", "Fitness", "Hyperparameters", "Lineage", "Return vs k",
                    "Evaluation"):
        assert f"<h2>{section}</h2>" in text
    imgs = re.findall(r'<img [^>]*src="([^"]+)"', text)
    assert len(imgs) == 5 and all(src.startswith("data:image/png;base64,") for src in imgs)
    assert "<script" not in text and "http://" not in text and "https://" not in text  # no server, no network
    assert "ensemble of 4" in text and "k=3" in text  # the evaluation and the sweep's table


def test_report_counts_the_members_at_each_end_of_the_runs_own_ranges(report):
    from aactool.rundir import load_population
    hp = load_population(report.parent).hparams
    text = report.read_text()
    # TINY's c range is [1, 2]: the table's c row counts the final members at each end
    at_1, at_2 = sum(h["c"] == 1 for h in hp), sum(h["c"] == 2 for h in hp)
    assert re.search(rf"<td class=\"l\">c</td><td class=\"\">1</td><td class=\"\">2</td><td class=\"\">{at_1}</td>"
                     rf"<td class=\"\">{at_2}</td>", text)
    assert "members sit at c = 1" not in text  # c = 1 is a floor: never a note


def test_report_notes_a_range_end_that_holds_half_the_members_and_leaves_out_what_is_not_searched(tmp_path):
    from types import SimpleNamespace
    from aactool.report import _range_section
    hp = [{"a": 10, "c": 40, "k": 3, "g": -1.0, "h": 1.75}] * 3 + [{"a": 4, "c": 1, "k": 1, "g": -3.0, "h": 1.75}]
    pop = SimpleNamespace(path=tmp_path, size=4, hparams=hp, k_max=3, epoch=2)
    (tmp_path / "config.yaml").write_text("fixed_hparams: {h: 1.75}\nsearch_space: {c: {max: 30}}\n")
    text = "".join(_range_section(pop))
    assert "<td class=\"l\">h</td>" not in text and "members sit at h" not in text  # h is fixed: not searched
    # 3 of 4 at a's max and at g's max: notes with the fix; c's range is the config's [1, 30], so c = 40 is at no end
    assert "3 of 4 members sit at a = 10, the most actor updates per step" in text and "search_space.a.max=20" in text
    assert "3 of 4 members sit at g = -1 (gamma 0.632)" in text and "search_space.g.max=-0.25" in text
    assert "3 of 4 members sit at k = 3" in text and "--set k_max=6" in text
    assert re.search(r'<td class="l">c</td><td class="">1</td><td class="">30</td><td class="">1</td><td class="">0</td>',
                     text) and "members sit at c" not in text
    (tmp_path / "config.yaml").write_text("evolve: false\n")  # sampled once and kept: no range to widen
    assert _range_section(pop) == []


def test_report_names_its_run_without_a_machine_path(report):
    sub = re.search(r"<p class='sub'>([^<]*)</p>", report.read_text()).group(1)
    assert sub.startswith("run · epoch") and str(report.parent.parent) not in sub


def test_report_without_evaluation_runs_no_episodes(report, tmp_path):
    out = build_report(report.parent, out=tmp_path / "r.html", evaluate=False)
    text = out.read_text()
    assert "<h2>Lineage</h2>" in text and "<h2>Evaluation</h2>" not in text


def _chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, *_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr",
                           "--log-level=0", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (make install adds it as root)")
def test_report_renders_in_headless_chromium(report, tmp_path):
    # every figure decodes (naturalWidth > 0): a copy of the page with a probe script, read back from the DOM
    probe = tmp_path / "probe.html"
    probe.write_text(report.read_text().replace(
        "</body>", "<script>addEventListener('load', () => document.body.setAttribute('data-imgs', "
                   "[...document.images].map(i => i.naturalWidth).join(',')))</script></body>"))
    dom = _chromium(tmp_path, "--dump-dom", probe.as_uri())
    widths = [int(w) for w in re.search(r'data-imgs="([^"]*)"', dom.stdout).group(1).split(",")]
    assert len(widths) == 5 and min(widths) > 300
    # the page itself: a screenshot, and no console message of any kind (errors included)
    shot = tmp_path / "shot.png"
    res = _chromium(tmp_path, "--window-size=1100,3000", "--hide-scrollbars", f"--screenshot={shot}", report.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    assert "CONSOLE" not in res.stderr and "Uncaught" not in res.stderr
    from matplotlib.image import imread
    pixels = imread(shot)
    assert pixels.shape[:2] == (3000, 1100)
    assert pixels.std() > 0.05  # not a blank page: text, tables and plots


def test_aac_train_ends_with_the_same_notes_on_the_final_population(tmp_path, monkeypatch):
    import json
    from types import SimpleNamespace
    import aactool.plots
    from aactool.cli.app import console
    from aactool.cli.train import _print_done
    hp = [{"a": 1, "c": 5, "k": 1, "g": -3.0, "h": 1.75}] * 3 + [{"a": 2, "c": 6, "k": 2, "g": -2.0, "h": 1.0}]
    (tmp_path / "config.yaml").write_text("k_max: 4\n")
    (tmp_path / "metrics.jsonl").write_text(json.dumps({"epoch": 3, "fitness/best": -1.5, "hparams": hp}) + "\n")
    run = SimpleNamespace(path=tmp_path, metrics=lambda: aactool.rundir.read_metrics(tmp_path))
    monkeypatch.setattr(aactool.plots, "run_plots", lambda path: [])
    with console.capture() as cap:
        _print_done(run)
    out = cap.get()
    assert "done" in out and "3 of 4 members sit at h = 1.75, the lowest target entropy" in out
    assert "--set search_space.h.max=2.5" in out and out.count("search range:") == 1  # a = 1, k = 1: floors
    (tmp_path / "config.yaml").write_text("k_max: 4\nevolve: false\n")
    with console.capture() as cap:
        _print_done(run)
    assert "search range" not in cap.get()
