"""Small helpers for what the commands print and write."""

from __future__ import annotations

from collections.abc import Iterable

import click


def warn(messages: Iterable[str]) -> None:
    """Print each warning on stderr as ``axxb: warning: ...``."""
    for message in messages:
        click.echo(f"axxb: warning: {message}", err=True)


def note(message: str) -> None:
    """An informational line on stderr (what was written where)."""
    click.echo(f"axxb: {message}", err=True)


def result_format(output: str | None, fmt: str | None) -> str:
    """yaml / json from an explicit --format, else from -o's extension, else yaml."""
    from axxb_cli.io.writers import format_from_path

    if fmt:
        return fmt
    if output and output != "-":
        detected = format_from_path(output)
        if detected is None:
            raise click.BadParameter(
                f"cannot tell the format of {output!r} from its extension; use .yaml, .yml "
                "or .json, or pass --format",
                param_hint="'-o' / '--output'",
            )
        return detected
    return "yaml"


def emit(text: str, output: str | None) -> None:
    """Write ``text`` atomically to ``output``, or to stdout when it is None or '-'."""
    if output and output != "-":
        from axxb_cli.io.writers import write_atomic

        write_atomic(output, text)
        note(f"wrote {output}")
    else:
        click.echo(text, nl=False)
