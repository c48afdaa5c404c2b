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
    from sandwarp.cli.evaluate import evaluate
    from sandwarp.cli.fit import fit
    from sandwarp.cli.physics import lift, simulate
    from sandwarp.cli.plan import plan
    from sandwarp.cli.run import run
    from sandwarp.cli.studio import studio
    from sandwarp.cli.video import render_video

    for command in (run, plan, fit, render_video, lift, simulate, evaluate, studio):
        app.add_command(command)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point."""
    _register()
    try:
        with sigterm_as_exit():
            app.main(args=argv, prog_name="sandwarp", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("Interrupted.", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except SandwarpError as exc:
        click.echo(f"Error: {exc}", err=True)
        sys.exit(1)
    except KeyboardInterrupt:
        click.echo("Interrupted.", err=True)
        sys.exit(130)
    except MemoryError:
        click.echo("Error: out of memory (try a smaller --size or fewer strokes)", err=True)
        sys.exit(1)
