"""``phenoskel report``: one self-contained HTML file of a run or a batch, rendered in headless
Chromium (the DOM after the scripts ran, and a screenshot), plus its refusals."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import zlib

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from _vine_scan import tiny_scan_folder
from phenoskel import atomic
from phenoskel.batch import run_batch
from phenoskel.cli import app
from phenoskel.outputs import result_folder
from phenoskel.report import BATCH_IMAGE_WIDTH, render_report, write_report
from phenoskel.report.page import _pick_overlays
from phenoskel.report.read import Figure
from phenoskel.vine.pipeline import VinePipelineConfig

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium; `make test` installs it as root)")


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """A vine batch of two tiny scans and one broken one, with a pruning-weight result inside."""
    root = tmp_path_factory.mktemp("report")
    dataset = root / "dataset"
    dataset.mkdir()
    tiny_scan_folder(dataset).rename(dataset / "vine_a")
    shutil.copytree(dataset / "vine_a", dataset / "vine_b")
    shutil.copytree(dataset / "vine_a", dataset / "vine_broken")
    (dataset / "vine_broken" / "frames" / "side_00" / "left.png").unlink()
    out = root / "results"
    run_batch(dataset, out, config=VinePipelineConfig(labels="given"), progress=False)
    _pruning_result(out / "pruning")
    return out


def _pruning_result(folder):
    """A real 'vine pruning-weight' result of 40 generated rows (Fig. 5.13, 5.14, Table 5.1)."""
    from phenoskel.vine import pruning

    rng = np.random.default_rng(0)
    vigour = rng.uniform(0, 1, 40)
    table = pd.DataFrame({"scan": [f"v{i}" for i in range(40)], "cane_voxels": 2000 + 3000 * vigour + rng.normal(0, 150, 40),
                          "cordon_voxels": 800 + rng.normal(0, 50, 40), "pole_distance": 1.2 + rng.normal(0, 0.05, 40),
                          "skeleton_length": 20 + 30 * vigour + rng.normal(0, 4, 40),
                          "cane_pixels": 1e5 * (1 + vigour) + rng.normal(0, 4e4, 40),
                          "cane_area": 0.1 * (1 + vigour) + rng.normal(0, 0.04, 40),
                          "pruning_weight": 0.2 + 1.5 * vigour + rng.normal(0, 0.08, 40)})
    config = pruning.PruningConfig(folds=5)
    report = pruning.pruning_report(table, config=config)
    with result_folder(folder, command="vine pruning-weight") as partial:
        pruning.write_report(report, table, partial, config=config)


def _chromium(tmp_path, url, *, screenshot: bool = True):
    """The DOM after the page's scripts ran, and a screenshot of its top (one Chromium run
    does both; a page scrolled to an #anchor is not captured reliably, so not both then)."""
    shot = tmp_path / "screenshot.png"
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
               "--virtual-time-budget=30000", "--window-size=1280,1400", "--dump-dom", url]
    if screenshot:
        command.insert(-2, f"--screenshot={shot}")
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout, shot if screenshot else None


def _not_blank(path) -> None:
    from PIL import Image

    pixels = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    assert pixels.std() > 10, "the screenshot is one flat colour"
    inked = (pixels.mean(axis=2) < 200).mean()  # text, table rules, points
    coloured = (np.ptp(pixels, axis=2) > 40).mean()  # the 3D view's points, links, overlays
    assert inked > 0.01 and coloured > 0.001, f"{inked:.4f} of the screenshot inked, {coloured:.4f} coloured"


@needs_chromium
def test_run_report_renders_table_figures_and_3d_view(batch, tmp_path):
    out = write_report(batch / "vine_a", tmp_path / "run.html")
    dom, shot = _chromium(tmp_path, out.as_uri())
    assert re.search(r'<html[^>]* data-ready-ms="[\d.]+"', dom), "the page never finished its first 3D view"
    assert re.search(r'<div class="view3d[^"]*"[^>]*data-plotted="1"', dom) and "<canvas" in dom  # WebGL drew
    phenotypes = json.loads((batch / "vine_a" / "phenotypes.json").read_text())
    assert f'data-v="{float(phenotypes["skeleton_length"])!r}"' in dom
    for name in ("skeleton_length", "iou_mean", "cane_voxels", "pose_registered.translation_mm", "skeleton.f1@1cm"):
        assert f"<td>{name}</td>" in dom
    overlays = sorted((batch / "vine_a" / "figures").glob("overlay_*.png"))
    assert len(overlays) == 4 and dom.count("Fig. 5.9 overlay") == len(overlays)
    assert _outside_scripts(dom).count('<img src="data:image/png;base64,') == len(overlays) + 1  # and the skeleton figure
    assert 'title="sort"' in dom  # the table script ran
    assert not re.search(r'(src|href)="(https?:|//)', _outside_scripts(dom))  # nothing from the network
    _not_blank(shot)


def _outside_scripts(page: str) -> str:
    """The page without its inline scripts (plotly.js names its own web site in comments)."""
    return re.sub(r"<script\b[^>]*>.*?</script>", "", page, flags=re.S)


@needs_chromium
def test_batch_report_lists_every_scan_and_draws_the_opened_one(batch, tmp_path):
    out = write_report(batch, tmp_path / "batch.html")
    dom, _ = _chromium(tmp_path, out.as_uri() + "#scan-vine_b", screenshot=False)
    assert re.search(r'<html[^>]* data-ready-ms="[\d.]+"', dom)
    for scan in ("vine_a", "vine_b", "vine_broken"):
        assert f'<a href="#scan-{scan}">{scan}</a>' in dom
    assert '<tr class="failed"><td><a href="#scan-vine_broken">' in dom
    assert "side_00/left.png" in dom  # the failure's reason
    opened = re.search(r'<details class="scan" id="scan-vine_b" open="">.*?</details>', dom, flags=re.S)
    assert opened and 'data-plotted="1"' in opened.group(0)
    closed = re.search(r'<details class="scan" id="scan-vine_a">.*?</details>', dom, flags=re.S)
    assert closed and 'data-built="1"' not in closed.group(0)  # drawn only when opened
    assert "Fig. 5.13" in dom and "Fig. 5.14" in dom and "Table 5.1" in dom
    assert dom.count('<h3>vine pruning-weight: pruning</h3>') == 1
    # A copy of the page that clicks headers once loaded and writes down the rows' order.
    clicks = tmp_path / "clicks.html"
    clicks.write_text(out.read_text().replace("</body>", _CLICKS + "</body>"))
    top, shot = _chromium(tmp_path, clicks.as_uri())
    assert 'data-built="1"' not in top and re.search(r'<html[^>]* data-ready-ms="[\d.]+"', top)  # nothing drawn unasked
    orders = dict(re.findall(r'data-order-(\w+)="([^"]*)"', top))
    assert orders["status_up"] == "vine_broken vine_a vine_b" and orders["status_down"] == "vine_a vine_b vine_broken"
    assert orders["length_up"].endswith("vine_broken") and orders["length_down"].endswith("vine_broken")  # missing last
    _not_blank(shot)


_CLICKS = """<script>
addEventListener("load", function () {
  var table = document.querySelector("#scans table"), heads = table.tHead.rows[0].cells, root = document.documentElement;
  function order() { return Array.prototype.map.call(table.tBodies[0].rows, function (r) { return r.cells[0].textContent; }).join(" "); }
  function column(name) { return Array.prototype.filter.call(heads, function (h) { return h.textContent === name; })[0]; }
  column("status").click(); root.setAttribute("data-order-status_up", order());
  column("status").click(); root.setAttribute("data-order-status_down", order());
  column("skeleton_length").click(); root.setAttribute("data-order-length_up", order());
  column("skeleton_length").click(); root.setAttribute("data-order-length_down", order());
});
</script>"""


def test_batch_report_shrinks_images_and_keeps_plotly_once(batch, tmp_path):
    page = render_report(batch, points=300, overlays=1)
    assert page.count("Plotly.newPlot") <= 2 and page.count("<script>") == 2  # plotly.js, the report's script
    overlays = re.findall(r'<img src="data:image/png;base64,[^"]*" width="(\d+)"[^>]* alt="overlay_[^"]*" loading="lazy">', page)
    assert len(overlays) == 2 and all(int(w) <= BATCH_IMAGE_WIDTH for w in overlays)  # one per finished scan
    views = [json.loads(v) for v in re.findall(r'<script type="application/json" id="view-\d+">(.*?)</script>', page)]
    assert len(views) == 2
    for view in views:
        clouds = [layer for layer in view["layers"] if layer["kind"] == "points"]
        assert sum(layer["n"] for layer in clouds) <= 300


def test_view_data_round_trips_the_coordinates(tmp_path):
    """A sorghum run (its files as 'sorghum run' writes them): the colour cloud, seed points and
    sites come back within half a grid step, the figure and truth are shown."""
    from PIL import Image

    from phenoskel.pointcloud import PointCloud
    from phenoskel.pointcloud.io import write_cloud

    rng = np.random.default_rng(1)
    cloud = rng.normal(0, 0.05, (5000, 3))
    colours = rng.integers(0, 255, (5000, 3), dtype=np.uint8)
    sites = rng.normal(0, 0.05, (7, 3))
    run = tmp_path / "panicle"
    with result_folder(run, command="sorghum run") as folder:
        write_cloud(folder / "clouds" / "panicle.ply", PointCloud(cloud, colours))
        write_cloud(folder / "clouds" / "seeds.ply", PointCloud(cloud[:50]))
        write_cloud(folder / "seed_sites.ply", PointCloud(sites))
        (folder / "figures").mkdir()
        Image.new("RGB", (300, 200), (200, 30, 30)).save(folder / "figures" / "pose_error.png")
        atomic.write_json(folder / "result.json", {"scan": "panicle_0007", "seed_count": 1490, "views": {"views_kept": 86},
                                                   "truth": {"pose_error_mm_median": 0.8, "per_view": {"a": {"x": 1}}}})
    page = render_report(run, points=1000)
    assert "Sorghum run: panicle_0007" in page and "<td>seed_count</td>" in page and "<td>pose_error_mm_median</td>" in page
    assert "Pose error of each view" in page and "per_view" not in page
    view = json.loads(re.search(r'id="view-0">(.*?)</script>', page).group(1))
    layers = {layer["name"]: layer for layer in view["layers"]}
    assert (layers["seed sites"]["n"], layers["seed points"]["n"], layers["panicle"]["n"]) == (7, 50, 943)
    grid = np.frombuffer(zlib.decompress(base64.b64decode(layers["seed sites"]["xyz"])), "<i2").reshape(-1, 3)
    back = np.asarray(view["origin"]) + grid * view["scale"]
    assert np.abs(back - sites).max() <= view["scale"] / 2 + 1e-12
    rgb = np.frombuffer(zlib.decompress(base64.b64decode(layers["panicle"]["extra"])), np.uint8).reshape(-1, 3)
    assert len(rgb) == 943 and any((rgb == c).all(axis=1).any() for c in colours[:200])


def test_pick_overlays_spreads_over_the_iou_ranking(tmp_path):
    figures = [Figure(tmp_path / f"overlay_{i}.png", "", "overlay", score) for i, score in enumerate([0.5, 0.2, 0.9, 0.4, float("nan")])]
    assert [f.score for f in _pick_overlays(figures, 1)] == [0.2]
    assert [f.score for f in _pick_overlays(figures, 2)] == [0.2, 0.9]  # the frames' order
    assert len(_pick_overlays(figures, 3)) == 3 and _pick_overlays(figures, 0) == []
    assert len(_pick_overlays(figures, 9)) == 5


def test_cli_report_refusals_are_one_line_exit_2(batch, tmp_path):
    runner = CliRunner()

    def report(*args):
        return runner.invoke(app, ["report", *map(str, args)])

    done = report(tmp_path, "-o", tmp_path.parent / "x.html")
    assert done.exit_code == 2 and "not a results folder" in done.output and len(done.output.strip().splitlines()) == 1
    assert report(tmp_path / "missing", "-o", tmp_path / "x.html").exit_code == 2
    assert "lies inside the input" in report(batch, "-o", batch / "report.html").output  # inputs never touched
    assert not (batch / "report.html").exists()
    foreign = tmp_path / "notes.html"
    foreign.write_text("<html>my notes</html>")
    done = report(batch / "vine_a", "--out", foreign)
    assert done.exit_code == 2 and "phenoskel did not write" in done.output
    assert foreign.read_text() == "<html>my notes</html>"
    assert "is a folder" in report(batch / "vine_a", "-o", tmp_path).output
    assert "pruning-weight' result; the report is made of" in report(batch / "pruning", "-o", tmp_path / "p.html").output
    assert report(batch, "-o", tmp_path / "b.html", "--analysis", batch / "vine_a").exit_code == 2
    assert report(batch / "vine_a", "-o", tmp_path / "r.html", "--points", "-1").exit_code == 2
    # an earlier report is replaced, atomically: no temporary file is left beside it
    for _ in range(2):
        done = report(batch / "vine_a", "-o", tmp_path / "r.html", "--points", "500")
        assert done.exit_code == 0, done.output
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".html") == ["notes.html", "r.html"]
    assert not list(tmp_path.glob(".r.*"))


def test_view_data_of_empty_layers_is_none_and_a_bad_segments_table_is_named(tmp_path):
    from phenoskel.pointcloud import PointCloud
    from phenoskel.pointcloud.io import write_cloud
    from phenoskel.report.encode import view_data
    from phenoskel.report.read import Layer

    write_cloud(tmp_path / "cane.ply", PointCloud(np.empty((0, 3))))
    (tmp_path / "segments.csv").write_text("start_x,start_y,start_z,end_x,end_y,end_z,radius,length,cluster\n")
    layers = [Layer("cane", "points", tmp_path / "cane.ply", "#d9a441"),
              Layer("skeleton", "segments", tmp_path / "segments.csv", "cluster")]
    assert view_data(layers, points=100) is None
    (tmp_path / "segments.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"segments.csv: no column\(s\) start_x"):
        view_data(layers, points=100)
    with pytest.raises(ValueError, match="points must be >= 0"):
        view_data(layers, points=-1)
