"""The `gcss` command's entry point: a Ctrl-C at any moment of its start-up (while typer and
the command modules are still being imported) ends with the one line and exit 130, as one
during a command does. At load it imports only `messages`, which imports nothing.
"""

from __future__ import annotations

from gcss_cli.cli.messages import INTERRUPTED, KEPT


def main() -> None:
    """Run the command line (`gcss_cli.cli.app`)."""
    import sys

    try:
        from gcss_cli.cli.app import app

        app(prog_name="gcss")
    except KeyboardInterrupt:
        sys.stderr.write(f"error: {INTERRUPTED}; {KEPT}\n")
        raise SystemExit(130) from None
