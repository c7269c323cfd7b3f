"""An HTML report of a run or a batch that opens in any browser, offline.

    phenoskel report RESULTS --out report.html

RESULTS is the ``--out`` of ``vine run``, ``vine batch``, ``sorghum run`` or ``sorghum batch``.
The report is one file: styles, scripts (plotly.js for the 3D view, a small script of its own
for the sortable tables), every image (PNG data URIs) and the 3D data are inline, so it needs
no network and can be mailed or archived as it is.

- **One run**: the phenotypes (sortable name / value table), the truth checks when the scan
  has a truth, an interactive 3D view of the skeleton over the subsampled clouds (vines: cane
  and cordon; panicles: the colour cloud, seed points and counted seed sites), every figure
  (Fig. 5.9 overlays with their IoU and the skeleton figure; the panicle pose-error and
  seed-scatter figures) and the stage timings.
- **A batch**: the table of all scans (sortable, failed scans marked, medians below) and the
  truth checks of all scans, the stage timings, then one collapsed section per scan with its
  headline values, two overlays (lowest and highest IoU; ``overlays``), its plots and a 3D
  view drawn when the section is opened (``#scan-NAME`` in the address opens one). Images are
  shrunk and quantised and clouds subsampled so a 144-vine report stays under 20 MB.
- **Analyses**: a ``vine pruning-weight`` result (Table 5.1, Fig. 5.13, Fig. 5.14) or a
  ``sorghum regress`` result (Fig. 3.15-3.18) inside RESULTS is included; ``analyses`` names
  others.

The file is written atomically. It may replace an earlier phenoskel report (marked by its
``<meta name="generator">``), never another file, and it must not lie inside RESULTS.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from phenoskel import atomic
from phenoskel.outputs import check_out_file

from .page import GENERATOR, Images, batch_page, run_page
from .read import BATCHES, find_analyses, read_analysis, read_batch, read_run, results_kind

RUN_POINTS = 20000  # cloud points of a run's 3D view
BATCH_POINTS = 1500  # per scan of a batch: 144 views take about 6 MB
BATCH_OVERLAYS = 2  # Fig. 5.9 overlays per scan of a batch: the lowest and the highest IoU
# A batch's thumbnails: overlays and plots this many pixels wide, in palettes of this many
# colours (about 16 kB an overlay, 17 kB a skeleton figure): a 144-vine report stays < 20 MB.
# Plots keep more colours than the overlays: 16 turn a plot's blue into grey.
BATCH_IMAGE_WIDTH, BATCH_PLOT_WIDTH = 200, 480
BATCH_OVERLAY_COLORS, BATCH_PLOT_COLORS = 16, 64

__all__ = ["write_report", "render_report", "results_kind", "RUN_POINTS", "BATCH_POINTS", "BATCH_OVERLAYS"]


def write_report(
    results: str | os.PathLike,
    out: str | os.PathLike,
    *,
    points: int | None = None,
    overlays: int = BATCH_OVERLAYS,
    analyses: Iterable[str | os.PathLike] = (),
) -> Path:
    """Write the HTML report of ``results`` to the file ``out``; returns ``out``.

    Parameters
    ----------
    results : path
        The ``--out`` of ``vine run``, ``vine batch``, ``sorghum run`` or ``sorghum batch``.
    out : path
        The HTML file: new, or an earlier phenoskel report (replaced atomically).
    points : int, optional
        Cloud points per 3D view (default :data:`RUN_POINTS` for a run, :data:`BATCH_POINTS`
        per scan of a batch).
    overlays : int
        Fig. 5.9 overlays shown per scan of a batch (a run shows all of them).
    analyses : paths
        ``vine pruning-weight`` / ``sorghum regress`` results to include besides those inside
        ``results``.

    Raises
    ------
    ValueError, FileNotFoundError
        ``results`` is not a results folder, an analysis is not one, or ``out`` is refused
        (a folder, a file phenoskel did not write, inside ``results``); one line naming it.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "counts.csv").write_text("scan,status,seed_count\\npanicle_0000,ok,1490\\n")
    >>> path = write_report(folder, folder.parent / (folder.name + ".html"))
    >>> "panicle_0000" in path.read_text()
    True
    """
    out = check_report_out(out, inputs=[results, *analyses])
    text = render_report(results, points=points, overlays=overlays, analyses=analyses)
    atomic.write_text(out, text)
    return out


def render_report(results: str | os.PathLike, *, points: int | None = None, overlays: int = BATCH_OVERLAYS,
                  analyses: Iterable[str | os.PathLike] = ()) -> str:
    """The report of ``results`` as an HTML string (see :func:`write_report`)."""
    if points is not None and points < 0:
        raise ValueError(f"points must be >= 0, got {points}")
    if overlays < 0:
        raise ValueError(f"overlays must be >= 0, got {overlays}")
    results = Path(results)
    command = results_kind(results)
    found = [read_analysis(p) for p in [*find_analyses(results), *map(Path, analyses)]]
    if command in BATCHES:
        images = Images(overlay_width=BATCH_IMAGE_WIDTH, plot_width=BATCH_PLOT_WIDTH,
                        overlay_colors=BATCH_OVERLAY_COLORS, plot_colors=BATCH_PLOT_COLORS)
        return batch_page(read_batch(results, command=command), found, images=images, overlays=overlays,
                          points=BATCH_POINTS if points is None else points)
    images = Images(overlay_width=800, plot_width=1400)
    return run_page(read_run(results, command=command), found, images=images,
                    points=RUN_POINTS if points is None else points)


def check_report_out(out: str | os.PathLike, *, inputs: Iterable[str | os.PathLike | None] = ()) -> Path:
    """Refuse an ``--out`` that is a folder, lies inside an input, or is a file that is not a
    phenoskel report (its first 2 KB carry the generator mark); return it resolved."""
    path = check_out_file(out, inputs=inputs)
    if path.exists():
        try:
            with open(path, "rb") as handle:
                head = handle.read(2048)
        except OSError as exc:
            raise ValueError(f"--out {out}: cannot be read to check it is a phenoskel report ({exc.strerror})") from None
        if f'<meta name="generator" content="{GENERATOR}'.encode() not in head:
            raise ValueError(f"--out {out} is a file phenoskel did not write; name a new file (an earlier report is replaced)")
    return path
