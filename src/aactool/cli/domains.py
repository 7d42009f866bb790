"""`aac domains` and `aac domains check NAME`."""
from __future__ import annotations

from typing import List, Optional

import typer
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from .app import console, domains_app
from .app import env_kwargs as env_kwargs_of


@domains_app.callback()
def domains_list(ctx: typer.Context):
    """List installed domain plugins with distribution, version and status."""
    if ctx.invoked_subcommand is not None:
        return
    from ..domains import discover
    infos = discover()
    table = Table(title="aactool domains")
    for col in ("name", "distribution", "version"):
        table.add_column(col, no_wrap=True)
    # status and description may shrink: with every column no_wrap, Rich squeezed the status
    # and version columns to zero width and cut names at 80 columns (e.g. piped output).
    # Plugin-supplied text is escaped / plain Text so a '[' in it is not taken as markup.
    table.add_column("status", overflow="fold")
    table.add_column("description", max_width=60)
    for i in infos:
        status = "[green]ok[/]" if i.status == "ok" else f"[red]{escape(i.status)}[/]"
        desc = Text(i.domain.description if i.domain else "", no_wrap=True, overflow="ellipsis")
        table.add_row(i.name, i.distribution, i.version, status, desc)
    console.print(table)
    console.print("also: gym:<gymnasium-id>, <module>:<callable>")


@domains_app.command("check")
def domains_check(
    name: str = typer.Argument(..., help="Domain to check."),
    env_kwargs: Optional[List[str]] = typer.Option(None, "--env-kwargs", help="key=value env kwargs."),
):
    """Run gymnasium's env checker and aactool's own checks on a domain."""
    from ..domains import resolve
    from ..checks import check_domain
    dom = resolve(name)
    results = check_domain(dom, env_kwargs_of(env_kwargs))
    failed = False
    for ok, msg in results:
        console.print(("[green]PASS[/] " if ok else "[red]FAIL[/] ") + escape(msg))
        failed |= not ok
    if failed:
        raise typer.Exit(1)
    console.print(f"[green]domain {name!r} passes all checks[/]")
