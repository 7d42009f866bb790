"""The ``aac`` command line: parses, builds a config, calls the library, prints with Rich.

One module per command family (``train``, ``take_home``: eval, sweep-k, ensemble, report;
``domains``); this one builds the app from them and runs it. All user errors are one red line
with a hint and exit code 2 (usage/config) or 1 (runtime); ``--debug`` shows the traceback.
"""
from __future__ import annotations

import importlib
import sys
import traceback
import warnings

from rich.markup import escape

from ..errors import AacError, AacWarning
from ..hardware import flush_denormals, main_thread_flushes, restore_denormals
from . import train  # noqa: F401,I001  (each module registers its commands on the app, in this order)
from . import take_home  # noqa: F401,E402
from . import domains  # noqa: F401,E402
from .app import app, console, domains_app, err_console  # noqa: F401  (re-exported)
from .train import eta_seconds  # noqa: F401


# ----------------------------------------------------------------------------- entry
def _click_classes(name: str) -> tuple[type[BaseException], ...]:
    """``name`` from every click typer may raise: its vendored copy (typer >= 0.2x, which does not
    raise ``click``'s classes) and the ``click`` package (older typer). Neither import is required."""
    found: list[type[BaseException]] = []
    for modname in ("typer._click.exceptions", "click.exceptions", "typer.exceptions"):
        try:
            mod = importlib.import_module(modname)
        except ImportError:
            continue
        cls = getattr(mod, name, None)
        if isinstance(cls, type) and cls not in found:
            found.append(cls)
    return tuple(found)


_CLICK_ERROR = _click_classes("ClickException")
_CLICK_EXIT = _click_classes("Exit")
_CLICK_ABORT = _click_classes("Abort")


def main(argv: list[str] | None = None) -> None:
    flushed_before = main_thread_flushes()
    flush_denormals()  # before torch's first parallel op, so its worker threads inherit the mode
    shown_before = warnings.showwarning
    warnings.showwarning = _showing_aac_warnings(shown_before)
    try:
        _main(sys.argv[1:] if argv is None else list(argv))
    finally:  # main() called in a Python process (tests, scripts) leaves its mode as it was
        warnings.showwarning = shown_before
        restore_denormals(flushed_before)


def _showing_aac_warnings(show_other):
    """``warnings.showwarning`` that prints the library's own warnings as one yellow line when
    they happen (not Python's two lines naming aactool's source), and the rest with ``show_other``."""
    def show(message, category, *args, **kwargs):
        if issubclass(category, AacWarning):
            err_console.print(f"[yellow]warning:[/] {escape(str(message))}", soft_wrap=True)
        else:
            show_other(message, category, *args, **kwargs)
    return show


def _main(args: list[str]) -> None:
    debug = "--debug" in args
    try:
        rc = app(args=args, standalone_mode=False, prog_name="aac")
    except AacError as exc:
        if debug:
            traceback.print_exc()
        err_console.print(f"[red]error:[/] {escape(exc.message)}"
                          + (f" [dim](hint: {escape(exc.hint)})[/]" if exc.hint else ""), soft_wrap=True)
        sys.exit(exc.exit_code)
    except _CLICK_EXIT as exc:
        sys.exit(exc.exit_code)
    except _CLICK_ABORT:
        err_console.print("[red]aborted[/]")
        sys.exit(130)
    except _CLICK_ERROR as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `aac`: typer has printed the help
            text = exc.format_message()
            if text.strip():
                console.print(text, markup=False, highlight=False)
            sys.exit(exc.exit_code)
        if debug:
            traceback.print_exc()
        ctx = getattr(exc, "ctx", None)
        where = ctx.command_path if ctx is not None else "aac"
        err_console.print(f"[red]error:[/] {escape(exc.format_message())} "
                          f"[dim](hint: see `{escape(where)} --help`)[/]", soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        err_console.print("[red]interrupted[/]")
        sys.exit(130)
    # with standalone_mode=False, typer returns (not raises) the code of a `raise typer.Exit(n)`
    if isinstance(rc, int) and not isinstance(rc, bool) and rc != 0:
        sys.exit(rc)


if __name__ == "__main__":
    main()
