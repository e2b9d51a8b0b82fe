"""How `tune ... --help` reads: plain text (no markup), conventional metavars, defaults beside the help.

The help is plain text, not rich markup: our help strings carry units in brackets (``[s]``,
``[samples]``, ``[rad, rad/s]``) that rich would take for markup tags and drop, and plain text
pipes and wraps like any other command's help. Metavars follow the usual convention instead of
typer's type names (``<str>``, ``<bool>``, ``<list[Path]>``): none on a flag, ``--port PORT`` on an
option that takes a value, an argument by its upper-case name (``LOG``, ``GAIN_FILE...``), in
brackets on the usage line when it may be left out.
"""

from __future__ import annotations

from typer import _click
from typer.core import TyperArgument, TyperCommand, TyperOption

__all__ = ["Command", "metavar"]


def metavar(param: _click.Parameter) -> str:
    """The conventional metavar of ``param``: its own if it names one, else ``--long-name`` or the argument's name in capitals."""
    if param.metavar:
        return param.metavar
    if isinstance(param, TyperOption):
        longest = max(param.opts, key=len)
        return longest.lstrip("-").replace("-", "_").upper()
    return (param.name or "").upper()


def _label(param: _click.Parameter) -> str:
    """The left column of the help: ``--port PORT``, ``--force``, ``GAIN_FILE...``."""
    if isinstance(param, TyperOption):
        opts = ", ".join([*param.opts, *param.secondary_opts])
        return opts if param.is_flag or param.count else f"{opts} {metavar(param)}"
    return metavar(param) + ("..." if param.nargs != 1 else "")


class Command(TyperCommand):
    """A `tune` subcommand whose help uses :func:`metavar` on its usage line and in its option list."""

    def collect_usage_pieces(self, ctx: _click.Context) -> list[str]:
        """``[OPTIONS]``, then each argument: ``LOG``, ``GAIN_FILE...``, ``[GAIN_FILE]...`` when it may be left out."""
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            if isinstance(param, TyperArgument):
                name = metavar(param) if param.required else f"[{metavar(param)}]"
                pieces.append(name + ("..." if param.nargs != 1 else ""))
        return pieces

    def get_short_help_str(self, limit: int = 45) -> str:
        """The command's one-line summary whole (click cuts it at ``limit`` characters with "..."): the group's help wraps
        it to the width instead."""
        return self.short_help or super().get_short_help_str(limit=10_000)

    def format_options(self, ctx: _click.Context, formatter: _click.HelpFormatter) -> None:
        """Arguments, then options, each with typer's help text and its ``[default: ...]``, under :func:`_label`."""
        sections: dict[str, list[tuple[str, str]]] = {"Arguments": [], "Options": []}
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is not None:
                sections["Options" if isinstance(param, TyperOption) else "Arguments"].append((_label(param), record[1]))
        for title, rows in sections.items():
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)
