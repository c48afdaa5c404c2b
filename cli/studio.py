"""``sandwarp studio [IMAGE | STROKES | PARTICLES]``: the sand in the browser, live."""

from __future__ import annotations

from pathlib import Path

import click

from sandwarp.cli.common import announced_device, device_option
from sandwarp.errors import SandwarpError
from sandwarp.resources import check_output_dir


def _read_source(source: Path | None, fit_size: int):
    """What the studio starts from, read and checked before anything is served:
    ("layer", None), ("particles", Particles), ("strokes", Strokes) or ("image", path)."""
    from sandwarp.images import image_header
    from sandwarp.physics.particles import PARTICLES_FORMAT, load_particles
    from sandwarp.safe_npz import npz_format
    from sandwarp.strokes import load_strokes

    if source is None:
        return "layer", None
    if not source.is_file():
        raise SandwarpError(f"input not found: {source}")
    if source.suffix.lower() != ".npz":
        image_header(source, max_side=fit_size)  # refuses what is not an image, or too small at the fit size
        return "image", source
    fmt = npz_format(source, strict=True)  # an unreadable file says why
    if fmt == PARTICLES_FORMAT:
        return "particles", load_particles(source)
    if fmt is not None and fmt.startswith("sandwarp.strokes"):
        return "strokes", load_strokes(source)
    raise SandwarpError(f"{source} is neither strokes.npz nor particles.npz (format {(fmt or '')[:60]!r})")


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
@device_option
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("studio"),
              show_default=True, help="Session folder: start.npz, saved states, edits.json, session.mp4 (and fit/ "
                                      "for an IMAGE). A folder holding an earlier session is refused unless "
                                      "--overwrite is given.")
@click.option("--overwrite", is_flag=True,
              help="Start over in an --out that holds an earlier session: its start.npz, fit/, edits.json, "
                   "studio.json and session.mp4 are replaced or removed (saved state_*.npz are kept, numbered on).")
@click.option("--budget", type=click.IntRange(8, 50_000_000), default=None,
              help="Particles to lift an image or strokes to, or of the blank layer (default 200k on a GPU, 20k on "
                   "the CPU).")
@click.option("--view", type=click.IntRange(16, 4096), default=None,
              help="Long side of the streamed view, px (default: the picture's size).")
@click.option("--preset", type=click.Choice(["preview", "paper"]), default="preview", show_default=True,
              help="Fit preset for an IMAGE.")
@click.option("--size", type=click.IntRange(16, 8192), default=None, help="Long side of the fit of an IMAGE, px.")
@click.option("--iterations", type=click.IntRange(1, 1_000_000), default=None, help="Fit iterations for an IMAGE.")
def studio(source, host, port, allow_hosts, device, out_dir, overwrite, budget, view, preset, size, iterations):
    """Play with the sand in a local web page: smear, pour, wipe, freeze, undo, record edits.json.

    Bound to anything but a loopback address (--host), the studio answers only requests that carry
    the random token of the URL it prints (…/?token=…), as Jupyter does.
    """
    from sandwarp.fit.config import preset_config
    from sandwarp.physics.lift import check_lift_memory
    from sandwarp.studio.server import WILDCARDS, StudioServer, allowed_hosts, is_loopback
    from sandwarp.resources import check_memory
    from sandwarp.studio.session import STUDIO_BYTES_PER_PARTICLE, Session, previous_session

    device = announced_device(device)
    check_output_dir(out_dir)
    earlier = previous_session(out_dir)
    if earlier and not overwrite:
        shown = ", ".join(earlier[:4]) + (", …" if len(earlier) > 4 else "")
        raise SandwarpError(f"{out_dir} holds an earlier studio session ({shown}); choose another --out, or pass "
                            f"--overwrite to replace it")
    fit_config = preset_config(preset, size=size, iterations=iterations)
    kind, data = _read_source(source, fit_config.size)
    budget = budget or (200_000 if device.startswith("cuda") else 20_000)
    if kind in ("image", "strokes"):
        check_lift_memory(budget)
    count = data.count if kind == "particles" else budget
    check_memory(count * STUDIO_BYTES_PER_PARTICLE, f"a studio of {count:,} particles",
                 "lower --budget" if kind != "particles" else "lift with a smaller --budget")
    if kind == "image" and device == "cpu":
        from sandwarp.cli.options import check_fit_image

        check_fit_image(source, fit_config, device)
    if not is_loopback(host):
        names = ", ".join(sorted(allowed_hosts(host, allow_hosts)))
        click.secho(f"WARNING: the studio is bound to {host}, not 127.0.0.1: anyone who can reach this machine on "
                    f"its port by one of the names {names} (--allow-host adds names) and has the token of the URL "
                    f"below can use it and download its files.", fg="red", bold=True, err=True)
    try:
        with StudioServer(host, port, allow_hosts) as server:
            url = server.url
            if host in WILDCARDS:
                url = f"http://127.0.0.1:{server.port}/" + (f"?token={server.token}" if server.token else "")
            click.echo(f"studio: open {url}   (Ctrl-C stops)")
            server.stage("preparing the sand")
            particles, strokes = _starting_sand(kind, data, out_dir, device, budget, preset, size, iterations,
                                                server.stage)
            h, w = particles.domain.image_size
            view_size = None if view is None else (max(1, round(view * h / max(h, w))),
                                                   max(1, round(view * w / max(h, w))))
            server.stage("starting the simulation")
            server.attach(Session(particles, out_dir, device=device, view_size=view_size, strokes=strokes,
                                  overwrite=overwrite))
            click.echo(f"studio: {particles.count} particles ready, session folder {out_dir}")
            server.wait()
    except OSError as exc:
        raise SandwarpError(f"cannot serve on {host}:{port}: {exc.strerror or exc}") from None
    except KeyboardInterrupt:
        click.echo("studio: stopped", err=True)
