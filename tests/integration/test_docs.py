"""Docs that cannot go stale: the site builds with --strict (broken links and pages left out of
the navigation fail it), every `aac` command in README.md and docs/ is parsed by the real CLI,
each plugin's defaults table matches its Domain.defaults, --help's defaults match the config's,
the Python blocks run, and the README stays short."""
from __future__ import annotations

import dataclasses
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PLUGIN_READMES = [ROOT / "domains" / d / "README.md" for d in ("aac-orgym", "aac-industrial-benchmark", "aac-dmc")] \
    + [ROOT / "examples" / "lot-sizing-plugin" / "README.md"]


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")), *PLUGIN_READMES]


def _fenced(text: str, langs: tuple[str, ...]) -> list[str]:
    return [m.group(2) for m in re.finditer(r"^```(\w*)[^\n]*\n(.*?)^```", text, re.S | re.M) if m.group(1) in langs]


PLACEHOLDER = re.compile(r"\[[^\]]*\]|…|\.\.\.|<[A-Za-z_ -]+>")  # [--optional parts], ellipses, <names>
NUMBERS = {"N": "2", "S": "2", "K": "2", "M": "2", "V": "1"}  # an option's number written as a letter


def aac_commands(text: str) -> list[str]:
    """Every `aac ...` command: shell lines of ```bash blocks (continuations joined, comments and
    prompts dropped, split at && ; |), and inline code spans that begin with `aac ` and hold no
    placeholder."""
    out = []
    for block in _fenced(text, ("bash", "sh", "shell", "console")):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"(^|\s)#.*$", "", line).strip().removeprefix("$ ")
            for part in re.split(r"&&|;|\|", line):
                words = part.strip().split()
                while words and re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", words[0]):  # FOO=1 aac ...
                    words = words[1:]
                if words[:1] == ["aac"]:
                    out.append(" ".join(words))
    for span in re.findall(r"(?<!`)`(aac [^`]+|--set [^`]+)`(?!`)", text):  # a span may wrap over a line break
        if not PLACEHOLDER.search(span):  # `--set a=1 ...` alone: as aac train's flags
            out.append(("aac train " if span.startswith("--set") else "") + " ".join(span.split()))
    return out


def parse_with_the_cli(command: str) -> None:
    """The real CLI's parser on ``command`` (make_context of each (sub)command: every option,
    its type and its arity checked, nothing run)."""
    import typer

    from aactool.cli import app
    words = [NUMBERS.get(w, w) for w in shlex.split(command)[1:] if w != "--help"]  # --help prints and exits
    cmd, ctx, name = typer.main.get_command(app), None, "aac"
    if not words:
        return
    while True:
        ctx = cmd.make_context(name, list(words), parent=ctx)
        if not hasattr(cmd, "list_commands"):  # a command, not a group (typer vendors its own click)
            return
        rest = list(getattr(ctx, "_protected_args", None) or getattr(ctx, "protected_args", []) or []) + list(ctx.args)
        if not rest:
            return
        sub = cmd.get_command(ctx, rest[0])
        if sub is None:
            raise LookupError(f"no such command {rest[0]!r}")
        cmd, name, words = sub, rest[0], rest[1:]


def test_every_aac_command_in_the_docs_parses():
    bad, seen = [], 0
    for path in doc_files():
        for command in aac_commands(path.read_text()):
            seen += 1
            try:
                parse_with_the_cli(command)
            except Exception as exc:  # click's UsageError, BadParameter, NoSuchOption, ...
                bad.append(f"{path.relative_to(ROOT)}: `{command}`: {type(exc).__name__}: {exc}")
    assert seen > 60, seen  # the extraction found the docs' commands
    assert not bad, "\n".join(bad)


def test_the_parser_catches_a_bad_command():
    for wrong in ("aac train --set epoch_steps=100 warmup_steps=1000", "aac eval --ensembel", "aac trian",
                  "aac train --steps many"):
        with pytest.raises(Exception):
            parse_with_the_cli(wrong)
    assert aac_commands("```bash\nFOO=1 aac eval --ensemble && aac report  # x\n```\n`aac sweep-k [...]`") == \
        ["aac eval --ensemble", "aac report"]


def _defaults_tables(text: str) -> list[tuple[list[str], dict[str, list[str]]]]:
    """Tables whose first header cell is 'training default': (domain columns, key -> values)."""
    out = []
    for m in re.finditer(r"^\| training default \|(.*)\|\n\|[-| ]+\|\n((?:\|.*\|\n)+)", text, re.M):
        domains = [c.strip().strip("`") for c in m.group(1).split("|")]
        rows = {}
        for line in m.group(2).splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0].strip("`")] = cells[1:]
        out.append((domains, rows))
    return out


def test_each_plugin_pages_defaults_table_is_its_domains_defaults():
    from aactool.domains import resolve
    from aactool.errors import DomainError
    checked = 0
    for path in PLUGIN_READMES[:3]:
        tables = _defaults_tables(path.read_text())
        assert tables, f"{path.relative_to(ROOT)} has no 'training default' table"
        for domains, rows in tables:
            for j, name in enumerate(domains):
                try:
                    defaults = dataclasses.asdict(resolve(name).defaults)
                except DomainError:
                    pytest.skip(f"domain {name} is not installed")
                assert set(rows) == set(defaults), (path.name, set(rows) ^ set(defaults))
                for key, values in rows.items():
                    assert float(values[j].replace(",", "")) == pytest.approx(defaults[key]), (path.name, name, key)
                checked += 1
    assert checked >= 4


def test_help_defaults_say_what_the_code_does():
    from typer.testing import CliRunner

    from aactool.callbacks import MlflowTracker
    from aactool.cli import app
    help_text = " ".join(CliRunner().invoke(app, ["train", "--help"], terminal_width=400).output.split())
    assert "sqlite:///mlflow.db" in help_text and "./mlruns" not in help_text
    assert "sqlite:///mlflow.db" in (MlflowTracker.__doc__ or "")


def test_the_readme_is_short_and_starts_with_what_a_user_needs():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, len(lines)
    head = "\n".join(lines[:120])
    for must in ("make install", "make test", "aac train", "aac eval", "aac report"):
        assert must in head, must


def test_the_python_blocks_of_the_docs_run(tmp_path):
    """```python blocks run, a page's blocks one after another in one process (a later block may
    use an earlier one's names), from a scratch folder; ```py marks a fragment, shown, not run."""
    pages = [(p, blocks) for p in doc_files() if (blocks := _fenced(p.read_text(), ("python",)))]
    assert len(pages) >= 3
    for i, (path, blocks) in enumerate(pages):
        cwd = tmp_path / f"page{i}"
        cwd.mkdir()
        (cwd / "page.py").write_text("\n".join(blocks))
        r = subprocess.run([sys.executable, "page.py"], cwd=cwd, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"{path.relative_to(ROOT)}:\n{r.stderr[-2000:]}"


def test_the_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("material")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600, env={**__import__("os").environ,
                                                                                    "NO_MKDOCS_2_WARNING": "1"})
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    cli = (tmp_path / "site" / "reference" / "cli" / "index.html").read_text()
    for command in ("aac train", "aac eval", "aac sweep-k", "aac ensemble", "aac report", "aac baseline"):
        assert command in cli, command
    assert "--anchor" in cli and "anchor_params" in (tmp_path / "site" / "reference" / "config" / "index.html").read_text()


DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
MACHINE = re.compile(r"\b(Xeon|EPYC|Ryzen|Core i\d|Apple M\d|H100|H200|A100|any CPU)\b")
FIGURE = re.compile(r"\d\.\d|\d,\d{3}|\d\s*±\s*\d")  # a measured number: decimals, thousands, mean ± s.e.


def undated_figures(text: str) -> list[str]:
    """The headings of the sections (the page's top and each ``## `` section) that hold a measured
    figure but name no date (YYYY-MM-DD) or no machine. Code blocks are not figures; a table's
    "measured on" cells and a "Measured 2026-12-20 on ..." line both count."""
    out = []
    for section in re.split(r"^(?=## )", text, flags=re.M):
        prose = re.sub(r"^```.*?^```", "", section, flags=re.S | re.M)
        if FIGURE.search(prose) and not (DATE.search(section) and MACHINE.search(section)):
            out.append(section.splitlines()[0] if section.strip() else "")
    return out


def test_every_results_figure_names_its_date_and_machine():
    pages = sorted((ROOT / "docs" / "results").glob("*.md"))
    assert pages
    missing = {p.name: found for p in pages if (found := undated_figures(p.read_text()))}
    assert not missing, f"results sections with figures but no date or machine: {missing}"


def test_the_date_check_finds_an_undated_figure():
    assert undated_figures("# T\n\n## Speed\n\nA step takes 1.25 s.\n") == ["## Speed"]
    assert undated_figures("# T\n\n## Speed\n\nMeasured 2026-12-20 on an Intel Xeon: a step takes 1.25 s.\n") == []
    assert undated_figures("# T\n\n## How\n\n```text\nepoch 1 1.87e+05\n```\nNo numbers here.\n") == []
