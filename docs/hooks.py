"""MkDocs hooks: the reference pages are generated from the code at build time, never copied by
hand, so they cannot go stale. ``reference/cli.md`` walks the Typer app's click commands (every
command, argument and option, with its help and default); ``reference/config.md`` lists every
``RunConfig`` field with its type, default and the docstring under it (what ``--help`` shows)."""
from __future__ import annotations

import dataclasses

from mkdocs.structure.files import File


def _cell(text) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def cli_markdown() -> str:
    import typer

    from aactool.cli import app
    root = typer.main.get_command(app)
    out = ["# CLI reference", "",
           "Generated from the `aac` command itself when the site is built (`aac COMMAND --help` prints the same).", ""]

    def walk(cmd, path: list[str]) -> None:
        name = " ".join(path)
        out.extend([f"## `{name}`", "", _cell(cmd.help or "").replace("\\|", "|")
                    + (" Its options go before the command: `aac --debug train ...`." if not path[1:] else ""), ""])
        params = [p for p in cmd.params if p.name != "help" and not getattr(p, "hidden", False)]
        if params:
            out.extend(["| argument / option | default | what |", "|---|---|---|"])
            for p in params:
                if p.param_type_name == "argument":
                    flag = f"`{p.name.upper()}`"
                else:
                    flag = ", ".join(f"`{o}`" for o in p.opts + p.secondary_opts)
                default = p.default
                shown = "" if default is None or callable(default) or default == () else f"`{default}`"
                if getattr(p, "is_flag", False) and default is False:
                    shown = ""
                out.append(f"| {flag} | {shown} | {_cell(getattr(p, 'help', '') or '')} |")
            out.append("")
        if hasattr(cmd, "list_commands"):  # a group (typer vendors its own click: no isinstance)
            for sub in cmd.list_commands(None):
                walk(cmd.get_command(None, sub), path + [sub])

    walk(root, ["aac"])
    return "\n".join(out) + "\n"


def config_markdown() -> str:
    from aactool.config import RunConfig, field_help
    out = ["# Config fields", "",
           "Every key of a config YAML, `--set key=value` and a run's `config.yaml`, generated from `RunConfig` when the "
           "site is built. A `null` default is filled by the domain's defaults or the `--algo` preset.", "",
           "| key | type | default | what |", "|---|---|---|---|"]
    for f in dataclasses.fields(RunConfig):
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = ""
        shown = "null" if default is None else default
        out.append(f"| `{f.name}` | `{_cell(f.type)}` | `{_cell(shown)}` | {_cell(field_help(f.name))} |")
    return "\n".join(out) + "\n"


GENERATED = {"reference/cli.md": cli_markdown, "reference/config.md": config_markdown}


def on_files(files, config):
    for path, make in GENERATED.items():
        files.append(File.generated(config, path, content=make()))
    return files
