"""The Typer app and the consoles every command module prints with."""
from __future__ import annotations

from typing import Any, List, Optional

import typer
from rich.console import Console

app = typer.Typer(
    name="aac",
    help="Automatic Actor-Critic: a self-tuning population of SAC agents for continuous control.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
domains_app = typer.Typer(help="List installed domains, or check one with `aac domains check NAME`.",
                          invoke_without_command=True)
app.add_typer(domains_app, name="domains")

console = Console(stderr=False, highlight=False)
err_console = Console(stderr=True, highlight=False)
_state = {"debug": False}


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors.")):
    _state["debug"] = debug


def env_kwargs(items: Optional[List[str]]) -> dict[str, Any]:
    from ..config_layers import parse_assignments
    return parse_assignments(items, "--env-kwargs")
