"""``phenoskel synth ...`` commands: generate synthetic scans with exact ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, get_args

import typer

from phenoskel.cli._common import user_errors

app = typer.Typer(help="Generate synthetic scans with exact ground truth.", no_args_is_help=True)

# The fixed choices of the options, as the generators name them (tests hold the two equal).
Lighting = Literal["night", "day", "mixed"]  # mixed: each vine draws night or day
Species = Literal["all", "kafir_compact", "caudatum_red", "durra_dense", "guinea_open", "bicolor_loose", "milo_bronze",
                  "grain_hybrid_red", "sweet_brown", "forage_tall", "dwarf_white"]  # all + synth.panicles.SPECIES
Background = Literal["lab", "field"]  # synth.panicles.BACKGROUNDS
LIGHTING_CHOICES = get_args(Lighting)
# What decides a panicle of a dataset, and the option that sets it.
_RECIPE_OPTIONS = {"panicle_seed": "--seed", "species": "--species", "background": "--background",
                   "resolution": "--resolution", "views_per_ring": "--views-per-ring"}


@app.command("vines")
def vines(
    out: Path = typer.Option(..., "--out", "-o", help="Dataset folder: new, empty or an earlier 'synth vines' dataset (complete vines in it are skipped)."),
    count: int = typer.Option(144, "--count", help="Number of vines; the thesis scanned 144 (Sec. 4.2)."),
    seed: int = typer.Option(0, "--seed", help="Dataset seed; vine i gets a seed derived from (seed, i)."),
    resolution: str = typer.Option("612x512", "--resolution", help="Image size WxH, or 'full' for 2448x2048."),
    lighting: Lighting = typer.Option("night", "--lighting", help="Flash at night, daylight, or mixed (each vine draws one)."),
    force: bool = typer.Option(False, "--force", help="Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."),
) -> None:
    """Generate COUNT dormant Concord vines, each scanned by the slider rig (14 stereo pairs).

    Writes OUT/vine_0000 ... in the phenoskel scan format (docs/scan_format.md), a
    contact_sheet.png per vine, and OUT/dataset.csv with the pruning weights.
    """
    with user_errors():
        _generate_vines(out, count=count, seed=seed, resolution=resolution, lighting=lighting, force=force)


def _generate_vines(out: Path, *, count: int, seed: int, resolution: str, lighting: str, force: bool = False) -> None:
    import numpy as np

    from phenoskel.datasets.synthetic import dataset_row, write_dataset_table, write_scan
    from phenoskel.outputs import resumable_folder
    from phenoskel.synth.rig import SliderRigConfig, scan_vine
    from phenoskel.synth.vines import generate_vine

    if count < 1:
        raise ValueError(f"--count must be at least 1, got {count}")
    if seed < 0:
        raise ValueError(f"--seed must be non-negative, got {seed}")
    if lighting not in LIGHTING_CHOICES:
        raise ValueError(f"--lighting must be one of {', '.join(LIGHTING_CHOICES)}, got {lighting!r}")
    rig_config = _rig_config(resolution, SliderRigConfig)
    shown, out = out, resumable_folder(out, command="synth vines", force=force)

    def recipe(index: int, vine_seed: int) -> dict:
        return {"vine_seed": vine_seed}

    def make(index: int, name: str, folder: Path, vine_seed: int, recipe: dict) -> dict:
        light = lighting
        if lighting == "mixed":
            light = ("night", "day")[int(np.random.default_rng(vine_seed).integers(2))]
        scan = scan_vine(generate_vine(seed=vine_seed), rig_config, seed=vine_seed, lighting=light, name=name)
        scan.metadata.update(recipe, resolution=[rig_config.width, rig_config.height])
        scan.metadata["row"] = dataset_row(scan)
        write_scan(scan, folder)
        return scan.metadata["row"]

    rows, made, skipped = _fill_dataset(out, "vine", count=count, seed=seed, recipe=recipe, make=make,
                                        options={"vine_seed": "--seed"})
    write_dataset_table(rows, out / "dataset.csv")
    typer.echo(f"{made} vines written, {skipped} already complete; table {shown / 'dataset.csv'}")


@app.command("panicles")
def panicles(
    out: Path = typer.Option(..., "--out", "-o", help="Dataset folder (created; complete panicles in it are skipped)."),
    count: int = typer.Option(100, "--count", help="Number of panicles; the thesis scanned 100 (Sec. 3.2)."),
    seed: int = typer.Option(0, "--seed", help="Dataset seed; panicle i gets a seed derived from (seed, i)."),
    resolution: str = typer.Option("720x540", "--resolution", help="Image size WxH, or 'full' for 1440x1080."),
    species: Species = typer.Option("all", "--species", help="A species preset (docs/synth_panicles.md), or 'all' to cycle through the 10."),
    background: Background = typer.Option("lab", "--background", help="lab (black cloth, flash) or field (stalks, leaves, daylight)."),
    views_per_ring: int = typer.Option(75, "--views-per-ring", help="Stereo pairs per ring (two rings; 75 gives the thesis's ~150)."),
    force: bool = typer.Option(False, "--force", help="Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."),
) -> None:
    """Generate COUNT sorghum panicles, each scanned on the UR5 double ring (150 stereo pairs).

    Writes OUT/panicle_0000 ... in the phenoskel scan format (docs/scan_format.md) with the
    exact seed truth (panicle_truth.npz), a contact_sheet.png per panicle, and OUT/dataset.csv
    with seed counts and weights. With --species all, panicle i is species i mod 10, so 100
    panicles are 10 per species.
    """
    with user_errors():
        _generate_panicles(out, count=count, seed=seed, resolution=resolution, species=species, background=background,
                           views_per_ring=views_per_ring, force=force)


def _generate_panicles(
    out: Path, *, count: int, seed: int, resolution: str, species: str, background: str, views_per_ring: int,
    force: bool = False,
) -> None:
    from dataclasses import replace

    from phenoskel.datasets.synthetic import PANICLE_DATASET_COLUMNS, write_dataset_table
    from phenoskel.outputs import resumable_folder
    from phenoskel.synth.panicles import BACKGROUNDS, SPECIES, PanicleConfig, generate_panicle
    from phenoskel.synth.ring_rig import RingRigConfig, write_panicle_scan

    if count < 1:
        raise ValueError(f"--count must be at least 1, got {count}")
    if seed < 0:
        raise ValueError(f"--seed must be non-negative, got {seed}")
    if species != "all" and species not in SPECIES:
        raise ValueError(f"--species: unknown species {species!r}; choose 'all' or one of {', '.join(SPECIES)}")
    if background not in BACKGROUNDS:
        raise ValueError(f"--background must be one of {', '.join(BACKGROUNDS)}, got {background!r}")
    if views_per_ring < 1:
        raise ValueError(f"--views-per-ring must be at least 1, got {views_per_ring}")
    rig_config = _rig_config(resolution, RingRigConfig)
    if views_per_ring != rig_config.views_per_ring:
        rig_config = replace(rig_config, views_per_ring=views_per_ring)
    out = resumable_folder(out, command="synth panicles", force=force)
    names = list(SPECIES)

    def recipe(index: int, panicle_seed: int) -> dict:
        return {
            "panicle_seed": panicle_seed,
            "species": names[index % len(names)] if species == "all" else species,
            "background": background,
            "resolution": [rig_config.width, rig_config.height],
            "views_per_ring": rig_config.views_per_ring,
        }

    def make(index: int, name: str, folder: Path, panicle_seed: int, recipe: dict) -> dict:
        config = PanicleConfig(species=recipe["species"], background=background, label=str((index + 1) % 1000))
        panicle = generate_panicle(config, seed=panicle_seed)
        return write_panicle_scan(panicle, folder, rig_config, seed=panicle_seed, metadata=recipe).metadata["row"]

    rows, made, skipped = _fill_dataset(out, "panicle", count=count, seed=seed, recipe=recipe, make=make,
                                        options=_RECIPE_OPTIONS)
    write_dataset_table(rows, out / "dataset.csv", columns=PANICLE_DATASET_COLUMNS)
    typer.echo(f"{made} panicles written, {skipped} already complete; table {out / 'dataset.csv'}")


def _fill_dataset(out: Path, kind: str, *, count: int, seed: int, recipe, make, options: dict) -> tuple[list, int, int]:
    """Generate scans ``<kind>_0000 ...`` into ``out``, skipping complete ones; returns the
    dataset rows and how many scans were made and skipped.

    Scan ``i`` is seeded from ``(seed, i)``; ``recipe(i, scan_seed)`` is what it is generated
    from (recorded in its scan.json) and ``make(i, name, folder, scan_seed, recipe)`` writes it
    and returns its row. A complete scan of another recipe is refused, naming the option
    (``options``: recipe key -> command-line option) that differs.
    """
    import numpy as np

    from phenoskel.datasets.synthetic import is_complete_scan, read_scan_index
    from phenoskel.progress import progress_bar

    rows, made, skipped = [], 0, 0
    with progress_bar(count, what=f"{kind}s") as bar:
        for index in range(count):
            name = f"{kind}_{index:04d}"
            folder = out / name
            scan_seed = int(np.random.SeedSequence([seed, index]).generate_state(1)[0])
            wanted = recipe(index, scan_seed)
            if is_complete_scan(folder):
                metadata = read_scan_index(folder).metadata
                differs = [key for key, value in wanted.items() if metadata.get(key) != value]
                if differs:
                    raise ValueError(f"{folder}: was generated with another {options[differs[0]]}; use a new --out folder")
                rows.append(metadata["row"])
                skipped += 1
            else:
                rows.append(make(index, name, folder, scan_seed, wanted))
                made += 1
            bar.advance(note=name)
    return rows, made, skipped


def _rig_config(resolution: str, config_type):
    if resolution == "full":
        return config_type.full_resolution()
    try:
        width, height = (int(v) for v in resolution.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution must be WxH (e.g. 612x512) or 'full', got {resolution!r}") from None
    return config_type(width=width, height=height)
