"""``phenoskel synth ...`` commands: generate synthetic scans with exact ground truth."""

from __future__ import annotations

from pathlib import Path

import typer

from phenoskel.cli._common import user_errors

app = typer.Typer(help="Generate synthetic scans with exact ground truth.", no_args_is_help=True)

LIGHTING_CHOICES = ("night", "day", "mixed")


@app.command("vines")
def vines(
    out: Path = typer.Option(..., "--out", help="Dataset folder (created; complete vines in it are skipped)."),
    count: int = typer.Option(144, "--count", help="Number of vines; the thesis scanned 144 (Sec. 4.2)."),
    seed: int = typer.Option(0, "--seed", help="Dataset seed; vine i gets a seed derived from (seed, i)."),
    resolution: str = typer.Option("612x512", "--resolution", help="Image size WxH, or 'full' for 2448x2048."),
    lighting: str = typer.Option("night", "--lighting", help="night, day, or mixed (each vine draws one)."),
) -> None:
    """Generate COUNT dormant Concord vines, each scanned by the slider rig (14 stereo pairs).

    Writes OUT/vine_0000 ... in the phenoskel scan format (docs/scan_format.md), a
    contact_sheet.png per vine, and OUT/dataset.csv with the pruning weights.
    """
    with user_errors():
        _generate_vines(out, count=count, seed=seed, resolution=resolution, lighting=lighting)


def _generate_vines(out: Path, *, count: int, seed: int, resolution: str, lighting: str) -> None:
    import numpy as np
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from phenoskel.datasets.synthetic import dataset_row, is_complete_scan, read_scan_index, write_dataset_table, write_scan
    from phenoskel.synth.rig import SliderRigConfig, scan_vine
    from phenoskel.synth.vines import generate_vine

    if count < 1:
        raise ValueError(f"--count must be at least 1, got {count}")
    if seed < 0:
        raise ValueError(f"--seed must be non-negative, got {seed}")
    if lighting not in LIGHTING_CHOICES:
        raise ValueError(f"--lighting must be one of {', '.join(LIGHTING_CHOICES)}, got {lighting!r}")
    rig_config = _rig_config(resolution, SliderRigConfig)
    out.mkdir(parents=True, exist_ok=True)
    columns = (TextColumn("vines"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    made = skipped = 0
    rows = []
    with Progress(*columns) as progress:
        task = progress.add_task("vines", total=count)
        for index in range(count):
            name = f"vine_{index:04d}"
            folder = out / name
            vine_seed = int(np.random.SeedSequence([seed, index]).generate_state(1)[0])
            light = lighting
            if lighting == "mixed":
                light = ("night", "day")[int(np.random.default_rng(vine_seed).integers(2))]
            if is_complete_scan(folder):
                metadata = read_scan_index(folder).metadata
                if metadata.get("vine_seed") != vine_seed:
                    raise ValueError(f"{folder}: was generated with another --seed; use a new --out folder")
                rows.append(metadata["row"])
                skipped += 1
            else:
                scan = scan_vine(generate_vine(seed=vine_seed), rig_config, seed=vine_seed, lighting=light, name=name)
                scan.metadata["vine_seed"] = vine_seed
                scan.metadata["resolution"] = [rig_config.width, rig_config.height]
                scan.metadata["row"] = dataset_row(scan)
                write_scan(scan, folder)
                rows.append(scan.metadata["row"])
                made += 1
            progress.advance(task)
    write_dataset_table(rows, out / "dataset.csv")
    typer.echo(f"{made} vines written, {skipped} already complete; table {out / 'dataset.csv'}")


def _rig_config(resolution: str, config_type):
    if resolution == "full":
        return config_type.full_resolution()
    try:
        width, height = (int(v) for v in resolution.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution must be WxH (e.g. 612x512) or 'full', got {resolution!r}") from None
    return config_type(width=width, height=height)
