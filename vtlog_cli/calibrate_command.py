"""`vtlog calibrate gelsight`: a GelSight's regression from colour change and pixel position to
surface gradient."""

from __future__ import annotations

from pathlib import Path

import click


@click.group()
def calibrate() -> None:
    """Calibrate a sensor."""


@calibrate.command()
@click.argument("frames", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--ball-radius",
    "ball_radius",
    type=click.FloatRange(min=0, min_open=True),
    required=True,
    help="Radius of the pressed ball, mm.",
)
@click.option(
    "--pixel-mm",
    "pixel_mm",
    type=click.FloatRange(min=0, min_open=True),
    required=True,
    help="Millimetres per GelSight pixel.",
)
@click.option(
    "-o",
    "--output",
    "out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Calibration JSON to write.",
)
def gelsight(frames: Path, ball_radius: float, pixel_mm: float, out: Path) -> None:
    """Fit a GelSight's photometric-stereo calibration on ball presses (FRAMES: a calibration pack
    in Taxim's dataPack.npz layout: the no-contact frame f0, the press frames imgs and each press's
    touch_center and touch_radius in pixels), after a held-out check (fit on the even presses,
    score the odd ones)."""
    from vtlog.gelsight.depth import fit_calibration, held_out_check, presses_from_datapack

    no_contact, presses = presses_from_datapack(frames)
    check = held_out_check(no_contact, presses, ball_radius_mm=ball_radius, pixel_mm=pixel_mm)
    click.echo(
        f"held-out check (fit on {check.fitted} presses, scored on {check.held_out}): contact circle "
        f"median IoU {check.median_iou:.2f}, max depth vs contact radius Spearman {check.spearman:.2f}"
    )
    calibration = fit_calibration(no_contact, presses, ball_radius_mm=ball_radius, pixel_mm=pixel_mm)
    calibration.save(out)
    click.echo(
        f"wrote {out} (fitted on all {len(presses)} presses, contact fraction {calibration.contact_fraction:g})"
    )
