"""``phenoskel skeletonize CLOUD --out DIR [--units m|mm|auto] [--config FILE]`` (thesis Sec. 5.3.2)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import typer

from phenoskel.cli._common import user_errors, warn


Units = Literal["m", "mm", "auto"]  # phenoskel.skeleton.scale.UNIT_TO_METRES and auto


def skeletonize(
    cloud: Path = typer.Argument(..., help="Point cloud: PLY, PCD, XYZ, NPZ (LAS/LAZ with laspy)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder for skeleton.ply, segments.csv, skeleton.swc, skeleton.png: new, empty or an earlier 'skeletonize' result (replaced atomically)."),
    config: Path = typer.Option(None, "--config", help="JSON or YAML file of SkeletonConfig fields, lengths in the cloud's units; the fields it sets are not scaled."),
    units: Units = typer.Option("auto", "--units", help="Units of the cloud's coordinates: m, mm, or auto (from its extent and point spacing). Outputs use the same units."),
    auto_scale: bool = typer.Option(True, "--auto-scale/--vine-scale", help="Derive every length of the config from the cloud's point spacing and branch thickness (default), or keep the vine defaults."),
    thesis: bool = typer.Option(False, "--thesis", help="Start from SkeletonConfig.thesis() (no cylinder fit, no bridging)."),
    png: bool = typer.Option(True, "--png/--no-png", help="Write the three-view PNG."),
    force: bool = typer.Option(False, "--force", help="Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."),
    drop_nonfinite: bool = typer.Option(
        False, "--drop-nonfinite", help="Skip points with NaN or infinite coordinates (organised PCD files mark missing pixels so) instead of refusing the cloud."
    ),
) -> None:
    """Skeletonize a plant point cloud (thesis Sec. 5.3.2) and write the skeleton exports.

    Every length of the config follows the cloud's own scale (point spacing, branch
    thickness) unless the config file sets it; outputs are in the cloud's units
    (skeleton_scale.json says which, and what was measured).
    """
    with user_errors():
        from phenoskel.atomic import write_json
        from phenoskel.outputs import check_out, result_folder
        from phenoskel.pointcloud import read_cloud
        from phenoskel.skeleton import SkeletonConfig, write_skeleton
        from phenoskel.skeleton.config import LENGTH_FIELDS
        from phenoskel.skeleton.plant import skeletonize_plant
        from phenoskel.skeleton.scale import UNIT_TO_METRES

        inputs = [cloud, config]
        check_out(out, command="skeletonize", inputs=inputs, force=force)
        values = _read_config(config) if config is not None else {}
        points = read_cloud(cloud, nonfinite="drop" if drop_nonfinite else "error").points
        base = SkeletonConfig.thesis() if thesis else SkeletonConfig()
        try:  # the file's own errors first, naming it (the checks do not depend on the units)
            SkeletonConfig.from_dict({**base.to_dict(), **values})
        except (TypeError, ValueError) as exc:  # a field of the wrong type fails a comparison
            raise ValueError(f"{config}: bad skeleton config: {exc}") from None
        result = skeletonize_plant(points, units=units, base=base, overrides=values, auto_scale=auto_scale,
                                   plant_terms=not thesis, warn=lambda message: warn(f"{cloud}: {message}"))
        skeleton, chosen, scale, settings = result.skeleton, result.units, result.scale, result.config
        to_metres = UNIT_TO_METRES[chosen]
        written_config = {k: (v / to_metres if k in LENGTH_FIELDS else v) for k, v in settings.to_dict().items()}
        report = {
            "units": chosen, "units_from": "detected" if units == "auto" else "--units",
            "scale": None if scale is None else {k: (v if k == "factor" else v / to_metres) for k, v in scale.as_dict().items()},
            "derived_lengths": [] if scale is None else [f for f in LENGTH_FIELDS if f not in values],
            "given_lengths": [f for f in LENGTH_FIELDS if f in values],
        }
        with result_folder(out, command="skeletonize", inputs=inputs, force=force) as folder:
            written = write_skeleton(skeleton, folder, png=png, units=chosen)
            write_json(folder / "skeleton_config.json", written_config)
            write_json(folder / "skeleton_scale.json", report)
        paths = {kind: out / path.name for kind, path in written.items()}

        summary = skeleton.summary()
        typer.echo(f"{cloud}: {len(points)} points, units {chosen}" + (" (detected)" if units == "auto" else ""))
        if scale is not None:
            typer.echo(
                f"scale: point spacing {scale.spacing / to_metres:.3g} {chosen}, branch thickness "
                f"{scale.thickness / to_metres:.3g} {chosen}, voxel {scale.voxel_size / to_metres:.3g} {chosen} "
                f"(vine lengths x {scale.factor:.3g})"
            )
        typer.echo(
            f"segments {summary['segments']}  clusters {summary['clusters']}  "
            f"junctions {summary['junctions']}  total length {skeleton.total_length:.4g} {chosen}"
        )
        for stage, seconds in skeleton.stage_seconds.items():
            typer.echo(f"  {stage:<26s} {seconds:7.3f} s")
        typer.echo(f"  {'total':<26s} {sum(skeleton.stage_seconds.values()):7.3f} s")
        for path in paths.values():
            typer.echo(f"wrote {path}")


def _read_config(path: Path) -> dict:
    from phenoskel.datasets.io import json_from_text, read_text

    text = read_text(path, what="config file")
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError as exc:
            raise ValueError(f"{path}: reading YAML needs PyYAML (pip install pyyaml); or use JSON") from exc
        try:
            values = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
    else:
        values = json_from_text(text, path)
    if not isinstance(values, dict):
        raise ValueError(f"{path}: the config must be a mapping of SkeletonConfig fields")
    return values
