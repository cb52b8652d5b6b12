"""The digital twin: ``damwatch synth``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import ParamsOpt, VerboseOpt, app, long_run, read_params, with_options


@app.command("synth")
def synth(
    out: Annotated[Path, typer.Option("--out", help="Folder to write.")],
    mode: Annotated[
        str,
        typer.Option(
            "--mode",
            help="twin (a dam with flights and truth), detector (YOLO training images) or pairs "
            "(control pairs from a known transform).",
        ),
    ] = "twin",
    dam: Annotated[str | None, typer.Option("--dam", help="Dam preset: case1 or case2 (synth.dam).")] = None,
    profile: Annotated[
        str | None, typer.Option("--profile", help="tiny, small or full (synth.profile).")
    ] = None,
    image_width: Annotated[
        int | None,
        typer.Option("--image-width", help="RGB width, px, of the profile's flight (synth.image_width)."),
    ] = None,
    epochs: Annotated[int | None, typer.Option("--epochs", help="Number of epochs (synth.epochs).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Overrides synth.seed.")] = None,
    images: Annotated[int, typer.Option("--images", help="detector mode: number of images.")] = 200,
    imgsz: Annotated[int, typer.Option("--imgsz", help="detector mode: image size, pixels.")] = 640,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress display.")] = False,
    verbose: VerboseOpt = False,
    params_file: ParamsOpt = None,
) -> None:
    """Make synthetic inputs with known truth (the digital twin)."""
    options = {"dam": dam, "profile": profile, "image_width": image_width, "epochs": epochs, "seed": seed}
    sp = with_options(read_params(params_file).synth, **options)
    log = typer.echo if verbose else None
    if mode == "twin":
        from damwatch.synth.twin import write_twin

        if quiet:
            summary = write_twin(out, sp, log=log)
        else:
            with long_run(None, verbose, prefect=False):
                summary = write_twin(out, sp, log=log)
        typer.echo(
            f"twin {sp.dam}/{sp.profile} seed {sp.seed}: {len(summary['epochs'])} epoch(s) × "
            f"{summary['images_per_epoch']} images, {summary['people_boxes']} person boxes, "
            f"{summary['seconds_total']:.1f} s → {out}"
        )
    elif mode == "detector":
        from damwatch.synth.detector import write_detector_dataset

        summary = write_detector_dataset(out, n_images=images, imgsz=imgsz, seed=sp.seed, dam=sp.dam, log=log)
        typer.echo(f"detector dataset: {images} images of {imgsz} px → {out}")
    elif mode == "pairs":
        from damwatch.synth.write import write_pairs_dataset

        for path in write_pairs_dataset(out, sp):
            typer.echo(f"wrote {path}")
    else:
        raise typer.BadParameter(
            f"unknown mode {mode!r}; available: twin, detector, pairs", param_hint="--mode"
        )
