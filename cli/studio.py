"""``sandwarp studio [IMAGE | STROKES | PARTICLES]``: the sand in the browser, live."""

from __future__ import annotations

import zipfile
from pathlib import Path

import click
import numpy as np

from sandwarp.cli.options import writable_dir
from sandwarp.errors import SandwarpError
from sandwarp.warp_bridge import resolve_device


def _npz_format(path: Path) -> str | None:
    """The ``format`` string of a sandwarp .npz file (None for anything else)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["format"]) if "format" in z.files else None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return None


def _read_source(source: Path | None):
    """What the studio starts from, read and checked before anything is served:
    ("layer", None), ("particles", Particles), ("strokes", Strokes) or ("image", path)."""
    from sandwarp.images import load_image
    from sandwarp.physics.particles import PARTICLES_FORMAT, load_particles
    from sandwarp.strokes import load_strokes

    if source is None:
        return "layer", None
    if not source.is_file():
        raise SandwarpError(f"input not found: {source}")
    if source.suffix.lower() != ".npz":
        load_image(source, max_side=16)  # refuses what is not an image
        return "image", source
    fmt = _npz_format(source)
    if fmt == PARTICLES_FORMAT:
        return "particles", load_particles(source)
    if fmt is not None and fmt.startswith("sandwarp.strokes"):
        return "strokes", load_strokes(source)
    raise SandwarpError(f"{source} is neither strokes.npz nor particles.npz (format {fmt!r})")


def _starting_sand(kind: str, data, out_dir: Path, device: str, budget: int, preset: str, size, iterations,
                   stage):
    """(particles, strokes or None) from ``_read_source``'s answer: fit an image, lift strokes, or lay
    an even layer of sand; ``stage(text)`` tells the page what is being prepared."""
    from sandwarp.physics.lift import lift_strokes
    from sandwarp.studio.scene import sand_layer

    if kind == "layer":
        click.echo("studio: no input, starting from an even layer of sand", err=True)
        return sand_layer(budget=budget), None
    if kind == "particles":
        return data, None
    strokes = data
    if kind == "image":
        from sandwarp.fit.api import fit_image
        from sandwarp.fit.config import preset_config

        config = preset_config(preset, size=size, iterations=iterations)
        text = f"fitting {data.name} (preset {preset}: {config.iterations} iterations at {config.size} px)"
        click.echo(f"studio: {text} into {out_dir / 'fit'}", err=True)
        stage(f"{text}; the terminal shows the progress")
        strokes = fit_image(data, out_dir / "fit", config, device).strokes
    text = f"lifting {strokes.n_strokes} strokes to at most {budget} particles"
    click.echo(f"studio: {text}", err=True)
    stage(text)
    return lift_strokes(strokes, budget=budget, device=device), strokes


@click.command()
@click.argument("source", metavar="[IMAGE | STROKES | PARTICLES]", required=False,
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to bind (anything but 127.0.0.1 "
              "exposes the studio to the network).")
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True, help="Port (0: any free one).")
@click.option("--allow-host", "allow_hosts", multiple=True,
              help="Another host name the page may be reached by (with --host other than 127.0.0.1).")
@click.option("--device", default="auto", show_default=True, help="auto, cpu or cuda[:N].")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("studio"),
              show_default=True, help="Session folder: start.npz, saved states, edits.json, session.mp4.")
@click.option("--budget", type=click.IntRange(8, 50_000_000), default=None,
              help="Particles to lift an image or strokes to, or of the blank layer (default 200k on a GPU, 20k on "
                   "the CPU).")
@click.option("--view", type=click.IntRange(16, 4096), default=None,
              help="Long side of the streamed view, px (default: the picture's size).")
@click.option("--preset", type=click.Choice(["preview", "paper"]), default="preview", show_default=True,
              help="Fit preset for an IMAGE.")
@click.option("--size", type=click.IntRange(16, 8192), default=None, help="Long side of the fit of an IMAGE, px.")
@click.option("--iterations", type=click.IntRange(1, 1_000_000), default=None, help="Fit iterations for an IMAGE.")
def studio(source, host, port, allow_hosts, device, out_dir, budget, view, preset, size, iterations):
    """Play with the sand in a local web page: smear, pour, wipe, freeze, undo, record edits.json."""
    from sandwarp.studio.server import LOCAL_HOSTS, WILDCARDS, StudioServer, allowed_hosts
    from sandwarp.studio.session import Session

    try:
        device = resolve_device(device)
    except ValueError as exc:
        raise SandwarpError(str(exc)) from None
    click.echo(f"device: {device}", err=True)
    writable_dir(out_dir)
    kind, data = _read_source(source)
    budget = budget or (200_000 if device.startswith("cuda") else 20_000)
    if host not in LOCAL_HOSTS:
        names = ", ".join(sorted(allowed_hosts(host, allow_hosts)))
        click.secho(f"WARNING: the studio is bound to {host}, not 127.0.0.1: anyone who can reach this machine on "
                    f"its port by one of the names {names} (--allow-host adds names) can use it and download its "
                    f"files.", fg="red", bold=True, err=True)
    try:
        with StudioServer(host, port, allow_hosts) as server:
            url = f"http://127.0.0.1:{server.port}/" if host in WILDCARDS else server.url
            click.echo(f"studio: open {url}   (Ctrl-C stops)")
            server.stage("preparing the sand")
            particles, strokes = _starting_sand(kind, data, out_dir, device, budget, preset, size, iterations,
                                                server.stage)
            h, w = particles.domain.image_size
            view_size = None if view is None else (max(1, round(view * h / max(h, w))),
                                                   max(1, round(view * w / max(h, w))))
            server.stage("starting the simulation")
            server.attach(Session(particles, out_dir, device=device, view_size=view_size, strokes=strokes))
            click.echo(f"studio: {particles.count} particles ready, session folder {out_dir}")
            server.wait()
    except OSError as exc:
        raise SandwarpError(f"cannot serve on {host}:{port}: {exc.strerror or exc}") from None
    except KeyboardInterrupt:
        click.echo("studio: stopped", err=True)
