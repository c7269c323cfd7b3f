"""``phenoskel skeletonize CLOUD --out DIR [--config FILE]`` (thesis Sec. 5.3.2)."""

from __future__ import annotations

from pathlib import Path

import typer

from phenoskel.cli._common import user_errors, warn


def skeletonize(
    cloud: Path = typer.Argument(..., help="Point cloud: PLY, PCD, XYZ, NPZ (LAS/LAZ with laspy)."),
    out: Path = typer.Option(..., "--out", help="Output folder for skeleton.ply, segments.csv, skeleton.swc, skeleton.png: new, empty or an earlier 'skeletonize' result (replaced atomically)."),
    config: Path = typer.Option(None, "--config", help="JSON or YAML file of SkeletonConfig fields."),
    thesis: bool = typer.Option(False, "--thesis", help="Start from SkeletonConfig.thesis() (no cylinder fit, no bridging)."),
    png: bool = typer.Option(True, "--png/--no-png", help="Write the three-view PNG."),
    force: bool = typer.Option(False, "--force", help="Also replace --out when it holds another phenoskel command's result (never a folder phenoskel did not write)."),
    drop_nonfinite: bool = typer.Option(
        False, "--drop-nonfinite", help="Skip points with NaN or infinite coordinates (organised PCD files mark missing pixels so) instead of refusing the cloud."
    ),
) -> None:
    """Skeletonize a plant point cloud (thesis Sec. 5.3.2) and write the skeleton exports."""
    with user_errors():
        from phenoskel.atomic import write_json
        from phenoskel.outputs import check_out, result_folder
        from phenoskel.pointcloud import read_cloud
        from phenoskel.skeleton import SkeletonConfig, skeletonize as run, write_skeleton
        from phenoskel.skeleton.checks import cloud_warnings

        inputs = [cloud, config]
        check_out(out, command="skeletonize", inputs=inputs, force=force)
        values = _read_config(config) if config is not None else {}
        base = SkeletonConfig.thesis() if thesis else SkeletonConfig()
        try:
            settings = SkeletonConfig.from_dict({**base.to_dict(), **values})
        except (TypeError, ValueError) as exc:  # a field of the wrong type fails a comparison
            raise ValueError(f"{config}: bad skeleton config: {exc}") from None
        points = read_cloud(cloud, nonfinite="drop" if drop_nonfinite else "error").points
        for message in cloud_warnings(points, settings):
            warn(f"{cloud}: {message}")
        skeleton = run(points, settings)
        with result_folder(out, command="skeletonize", inputs=inputs, force=force) as folder:
            written = write_skeleton(skeleton, folder, png=png)
            write_json(folder / "skeleton_config.json", settings.to_dict())
        paths = {kind: out / path.name for kind, path in written.items()}

        summary = skeleton.summary()
        typer.echo(f"{cloud}: {len(points)} points")
        typer.echo(
            f"segments {summary['segments']}  clusters {summary['clusters']}  "
            f"junctions {summary['junctions']}  total length {summary['total_length_m']:.3f} m"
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
