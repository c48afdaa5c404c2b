"""``sandwarp batch INPUTS... -o OUT_DIR``: ``sandwarp run`` on many images, on local workers or on Ray."""

from __future__ import annotations

from pathlib import Path

import click

from sandwarp.batch import DEFAULT_RETRIES, ENGINES, MANIFEST, RUN_OWN_PARAMS, run_batch
from sandwarp.cli.run import run
from sandwarp.errors import SandwarpError


@click.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: <name>/ per image (what `sandwarp run` makes), manifest.json, logs/.")
@click.option("--engine", type=click.Choice(ENGINES), default="local", show_default=True,
              help="local: worker processes on this machine; ray: one Ray task per image (pip install "
                   "\"sandwarp[ray]\").")
@click.option("--workers", type=click.IntRange(1, 4096), default=None,
              help="local: images at a time (default: one per visible GPU; on the CPU min(CPUs, 4), "
                   "at most one per CPU).")
@click.option("--address", default=None,
              help="ray: the cluster to join (auto, HOST:PORT or ray://HOST:PORT); default $RAY_ADDRESS, "
                   "else a local Ray for the batch.")
@click.option("--gpus-per-task", type=click.FloatRange(0, 1024), default=None,
              help="ray: GPUs of every image's task (fractions share a GPU); default 1 where the cluster has "
                   "GPUs and --device is not cpu, else 0.")
@click.option("--retries", type=click.IntRange(0, 1000), default=DEFAULT_RETRIES, show_default=True,
              help="Times an image runs again after its worker died (killed, out of memory) before it is "
                   "recorded as failed.")
def batch(inputs, out_dir, engine, workers, address, gpus_per_task, retries, **options):
    """Run `sandwarp run` on every image of INPUTS (files, folders, glob patterns) into OUT_DIR/<name>/.

    OUT_DIR/manifest.json records each image's status, attempts, error, timings and PSNR; running
    the same command again skips the images done and runs the failed ones again. The other
    options are `sandwarp run`'s, for every image.
    """
    result = run_batch(inputs, out_dir, options, engine, workers=workers, address=address,
                       gpus_per_task=gpus_per_task, retries=retries)
    click.echo(result.table())
    if result.failed:
        raise SandwarpError(f"{len(result.failed)} of {len(result.images)} images failed "
                            f"(see {result.out_dir / MANIFEST} and {result.out_dir / 'logs'})")


batch.params[2:2] = [p for p in run.params if p.name not in RUN_OWN_PARAMS]  # run's options, after -o
