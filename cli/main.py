"""The ``sandwarp`` command: one library call per subcommand; input errors become ``Error: …``, exit 1."""

from __future__ import annotations

import sys

import click

from sandwarp.atomic import sigterm_as_exit
from sandwarp.errors import SandwarpError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="sandwarp")
def app() -> None:
    """Turn one image into a sand-painting process (SandSim on NVIDIA Warp).

    Stages: plan → fit → render-video, and lift → simulate for the physical sand.
    `sandwarp run IMAGE -o OUT` chains them.
    """


def _register() -> None:
    from sandwarp.cli.batch import batch
    from sandwarp.cli.evaluate import evaluate
    from sandwarp.cli.fit import fit
    from sandwarp.cli.physics import lift, simulate
    from sandwarp.cli.plan import plan
    from sandwarp.cli.run import run
    from sandwarp.cli.studio import studio
    from sandwarp.cli.video import render_video

    for command in (run, batch, plan, fit, render_video, lift, simulate, evaluate, studio):
        app.add_command(command)


def _path_problem(exc: click.BadParameter) -> bool:
    """A bad file or folder argument (click's own existence/kind checks), not a bad option value."""
    return exc.param is not None and isinstance(getattr(exc.param, "type", None), click.Path)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: every failure the user can fix is one ``Error: …`` line and exit 1;
    Ctrl-C (also while the commands' modules are imported) is ``Interrupted.`` and exit 130."""
    try:
        _register()  # imports torch and Warp: seconds in which Ctrl-C must not print a traceback
        with sigterm_as_exit():
            app.main(args=argv, prog_name="sandwarp", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("Interrupted.", err=True)
        sys.exit(130)
    except click.BadParameter as exc:
        if not _path_problem(exc):
            exc.show()
            sys.exit(exc.exit_code)
        click.echo(f"Error: {exc.format_message()}", err=True)
        sys.exit(1)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except SandwarpError as exc:
        click.echo(f"Error: {_one_line(str(exc))}", err=True)
        sys.exit(1)
    except KeyboardInterrupt:
        click.echo("Interrupted.", err=True)
        sys.exit(130)
    except MemoryError:
        click.echo("Error: out of memory (try a smaller --size, --budget or fewer strokes)", err=True)
        sys.exit(1)
    except OSError as exc:  # disk full, permission denied, a path that vanished …
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        click.echo(f"Error: {exc.strerror or exc}{where}", err=True)
        sys.exit(1)
    except Exception as exc:  # PIL's decompression-bomb guard, wherever an image is opened (plan masks …)
        if type(exc).__name__ != "DecompressionBombError":
            raise
        click.echo(f"Error: {_one_line(str(exc))}", err=True)
        sys.exit(1)


def _one_line(text: str) -> str:
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return " ".join(lines) if lines else "failed"
