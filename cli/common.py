"""What several commands do alike with their ``--device`` option."""

from __future__ import annotations

import click

from sandwarp.warp_bridge import resolve_device

device_option = click.option("--device", default="auto", show_default=True, help="auto, cpu or cuda[:N].")


def announced_device(name: str) -> str:
    """``--device`` resolved (``auto`` → ``cuda:0`` or ``cpu``) and said on stderr as ``device: …``.

    Raises:
        DeviceError: an unknown device, or CUDA asked for where there is none (a ``SandwarpError``:
            the command's ``Error: …`` line).
    """
    device = resolve_device(name)
    click.echo(f"device: {device}", err=True)
    return device
