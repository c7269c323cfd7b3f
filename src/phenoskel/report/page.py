"""The report's HTML: one self-contained page (styles, scripts, images and 3D data inline)."""

from __future__ import annotations

import html
import json
import math
from importlib import resources
from pathlib import Path

from phenoskel import __version__
from phenoskel.outputs import safe_output_name
from phenoskel.report.encode import png_data_uri, view_data
from phenoskel.report.read import HEADLINE, Analysis, Batch, Figure, Run

GENERATOR = "phenoskel report"  # the mark of a report file: an earlier report may be replaced
_NOT_IN_TABLE = ("scan_name", "settings", "error")  # the folder name is the key; hash and error shown apart
_SIDE_BY_SIDE = {"phenotypes": ' class="column"', "truth": ' class="column"', "timings": ' class="column"'}  # a run's short tables


class Images:
    """How figures are inlined: widths (pixels) and palette sizes (None: lossless colours) of
    the overlays (camera images) and of the plots."""

    def __init__(self, *, overlay_width: int, plot_width: int, overlay_colors: int | None = None,
                 plot_colors: int | None = None) -> None:
        self.overlay_width, self.plot_width = overlay_width, plot_width
        self.overlay_colors, self.plot_colors = overlay_colors, plot_colors

    def img(self, figure: Figure, *, lazy: bool) -> str:
        overlay = figure.kind == "overlay"
        uri, w, h = png_data_uri(figure.path, max_width=self.overlay_width if overlay else self.plot_width,
                                 colors=self.overlay_colors if overlay else self.plot_colors)
        loading = ' loading="lazy"' if lazy else ""
        return (f'<figure><img src="{uri}" width="{w}" height="{h}" alt="{_e(figure.path.name)}"{loading}>'
                f"<figcaption>{_e(figure.caption)}</figcaption></figure>")


def run_page(run: Run, analyses: list[Analysis], *, points: int, images: Images) -> str:
    """The page of one ``vine run`` / ``sorghum run`` result."""
    views = _Views()
    parts = [f"<h1>{_e(run.crop.capitalize())} run: {_e(run.name)}</h1>",
             _meta(run.folder, f"settings {run.settings_hash}" if run.settings_hash else None)]
    sections = []
    view = views.add(run, points=points, auto=True)
    if view:
        sections.append(("view3d", "3D view", view + _view_note(run, points)))
    sections.append(("phenotypes", "Phenotypes", _key_value_table(run.values, "phenotype")))
    if run.truth:
        sections.append(("truth", "Truth checks", _key_value_table({k[len("truth."):]: v for k, v in run.truth.items()}, "check")))
    if run.timings:
        sections.append(("timings", "Timings", _key_value_table(run.timings, "stage", value="seconds")))
    if run.figures:
        body = "".join(images.img(f, lazy=False) for f in run.figures)
        sections.append(("figures", "Figures", f'<div class="figures">{body}</div>'))
    if analyses:
        sections.append(("analyses", "Analyses", "".join(_analysis(a, images) for a in analyses)))
    if run.warnings:
        sections.append(("warnings", "Warnings", "<ul>" + "".join(f"<li>{_e(w)}</li>" for w in run.warnings) + "</ul>"))
    return _page(f"{run.crop} run {run.name}", parts, sections, views)


def _batch_columns(batch: Batch) -> tuple[list[str], list[str]]:
    """The batch table's value columns and truth columns, in the table's order."""
    values = [c for c in batch.columns if c not in ("scan", "status", *_NOT_IN_TABLE) and not c.startswith("truth.")]
    truth = [c for c in batch.columns if c.startswith("truth.")]
    return values, truth


def batch_page(batch: Batch, analyses: list[Analysis], *, points: int, overlays: int, images: Images) -> str:
    """The page of a ``vine batch`` / ``sorghum batch`` result: the table, then each scan."""
    views = _Views()
    statuses = [str(r.get("status", "ok")) for r in batch.rows]
    counts = ", ".join(f"{statuses.count(s)} {s}" for s in sorted(set(statuses)))
    hashes = sorted({str(r["settings"]) for r in batch.rows if _present(r.get("settings"))})
    parts = [f"<h1>{_e(batch.crop.capitalize())} batch: {len(batch.rows)} scans</h1>",
             _meta(batch.folder, counts + (f"; settings {', '.join(hashes)}" if hashes else ""))]
    values, truth = _batch_columns(batch)
    sections = [("scans", "Scans", _batch_table(batch, ["status", *values], link=True))]
    if truth:
        sections.append(("truth", "Truth checks", _batch_table(batch, truth, link=True)))
    if analyses:
        sections.append(("analyses", "Analyses", "".join(_analysis(a, images) for a in analyses)))
    if batch.timings:
        sections.append(("timings", "Timings", _timings_table(batch.timings)))
    each = [_scan_section(batch, row, views, points=points, overlays=overlays, images=images) for row in batch.rows]
    sections.append(("each", "Each scan", '<p class="note">Open a scan to see its figures and draw its 3D view.</p>'
                     + "".join(each)))
    return _page(f"{batch.crop} batch {batch.folder.name}", parts, sections, views)


# --- sections -------------------------------------------------------------------------------

def _scan_section(batch: Batch, row: dict, views: "_Views", *, points: int, overlays: int, images: Images) -> str:
    scan = str(row["scan"])
    status = str(row.get("status", "ok"))
    run = batch.runs.get(scan)
    headline = ", ".join(f"{k} {_text(row[k])}" for k in HEADLINE[batch.crop] if _present(row.get(k)))
    label = f'<span class="status-{_e(status)}">{_e(status)}</span>'
    body = []
    if status != "ok":
        body.append(f'<p class="error">{_e(row.get("error") or "no result")}</p>')
    if run is not None:
        view = views.add(run, points=points, auto=False)
        if view:
            body.append(view + _view_note(run, points))
        chosen = _pick_overlays(run.figures, overlays) + [f for f in run.figures if f.kind != "overlay"]
        if chosen:
            body.append('<div class="figures">' + "".join(images.img(f, lazy=True) for f in chosen) + "</div>")
        shown = sum(f.kind == "overlay" for f in chosen)
        total = sum(f.kind == "overlay" for f in run.figures)
        if total > shown:
            body.append(f'<p class="note">{shown} of {total} overlays shown (lowest and highest IoU); '
                        f"all are in {_e(run.folder / 'figures')}.</p>")
    return (f'<details class="scan" id="{_e(_anchor(scan))}"><summary><b>{_e(scan)}</b> {label}'
            f"{' &middot; ' + _e(headline) if headline else ''}</summary>{''.join(body)}</details>")


def _analysis(analysis: Analysis, images: Images) -> str:
    parts = [f"<h3>{_e(analysis.command)}: {_e(analysis.folder.name)}</h3>", _meta(analysis.folder, None)]
    for name, columns, rows in analysis.tables:
        parts.append(f"<p>{_e(name)}</p>" + _table(columns, rows))
    for name, text in analysis.texts:
        parts.append(f"<p>{_e(name)}</p><pre>{_e(text)}</pre>")
    if analysis.figures:
        parts.append('<div class="figures">' + "".join(images.img(f, lazy=False) for f in analysis.figures) + "</div>")
    return "".join(parts)


def _pick_overlays(figures: list[Figure], count: int) -> list[Figure]:
    """``count`` overlays spread over the IoU ranking: 1 the lowest, 2 the lowest and the
    highest, ...; overlays without a finite IoU only when those with one run out."""
    overlays = [f for f in figures if f.kind == "overlay"]
    if count <= 0 or not overlays:
        return []
    if count >= len(overlays):
        return overlays
    scored = sorted((f for f in overlays if f.score is not None and math.isfinite(f.score)), key=lambda f: f.score)
    unscored = [f for f in overlays if f not in scored]
    picked = []
    if scored:
        wanted = min(count, len(scored))
        picked = [scored[i] for i in sorted({round(k * (len(scored) - 1) / max(wanted - 1, 1)) for k in range(wanted)})]
    picked += unscored[:count - len(picked)]
    return [f for f in overlays if any(f is p for p in picked)]  # in the frames' order


# --- tables ---------------------------------------------------------------------------------

def _key_value_table(values: dict, key: str, *, value: str = "value") -> str:
    return _table([key, value], [[k, v] for k, v in values.items()])


def _table(columns: list[str], rows: list[list], *, foot: list | None = None, row_class=None, links=None) -> str:
    head = "".join(f"<th>{_e(c)}</th>" for c in columns)
    body = []
    for i, row in enumerate(rows):
        cells = []
        for j, value in enumerate(row):
            text = _text(value)
            if j == 0 and links is not None:
                text = f'<a href="#{_e(links[i])}">{_e(text)}</a>'
            else:
                text = _e(text)
            cells.append(f"<td{_sort_value(value)}{'' if _present(value) else ' class=missing'}>{text}</td>")
        css = f' class="{row_class(i)}"' if row_class and row_class(i) else ""
        body.append(f"<tr{css}>{''.join(cells)}</tr>")
    footer = ""
    if foot is not None:
        footer = "<tfoot><tr>" + "".join(f"<td>{_e(_text(v))}</td>" for v in foot) + "</tr></tfoot>"
    return (f'<div class="scroll"><table class="sortable"><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody>{footer}</table></div>")


def _batch_table(batch: Batch, columns: list[str], *, link: bool) -> str:
    rows = [[r["scan"], *[r.get(c) for c in columns]] for r in batch.rows]
    ok = [r for r in batch.rows if r.get("status", "ok") == "ok"]
    foot = [f"median of {len(ok)} ok"] + [_median([r.get(c) for r in ok]) for c in columns]
    failed = {i for i, r in enumerate(batch.rows) if r.get("status", "ok") != "ok"}
    return _table(["scan", *columns], rows, foot=foot, row_class=lambda i: "failed" if i in failed else "",
                  links=[_anchor(str(r["scan"])) for r in batch.rows] if link else None)


def _timings_table(timings: list[dict]) -> str:
    stages = [k for k in timings[0] if k != "scan"]
    rows = []
    for stage in stages:
        seconds = sorted(float(t[stage]) for t in timings if _number(t.get(stage)))
        if seconds:
            rows.append([stage, _median(seconds), seconds[-1], sum(seconds)])
    return f'<p class="note">{len(timings)} scans, seconds per stage.</p>' + _table(["stage", "median", "max", "sum"], rows)


# --- the page -------------------------------------------------------------------------------

class _Views:
    """The 3D views of a page: each a div and its data (JSON) placed at the end of the page."""

    def __init__(self) -> None:
        self.data: list[str] = []

    def add(self, run: Run, *, points: int, auto: bool) -> str:
        data = view_data(run.layers, points=points)
        if data is None:
            return ""
        ident = f"view-{len(self.data)}"
        self.data.append(f'<script type="application/json" id="{ident}">{_json(data)}</script>')
        return f'<div class="view3d" data-view="{ident}"{" data-auto" if auto else ""}></div>'


def _page(title: str, header: list[str], sections: list[tuple[str, str, str]], views: _Views) -> str:
    nav = "<nav>" + "".join(f'<a href="#{ident}">{_e(name)}</a>' for ident, name, _ in sections) + "</nav>"
    body = "".join(f'<section id="{ident}"{_SIDE_BY_SIDE.get(ident, "")}><h2>{_e(name)}</h2>{content}</section>'
                   for ident, name, content in sections)
    plotly = f"<script>{_plotly_js()}</script>" if views.data else ""
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><meta name="generator" content="{GENERATOR} {__version__}">\n'
        f'<meta name="viewport" content="width=device-width, initial-scale=1"><title>{_e(title)}</title>'
        f"<style>{_asset('report.css')}</style>{plotly}</head>\n"
        f"<body>{''.join(header)}{nav}{body}{''.join(views.data)}<script>{_asset('report.js')}</script></body></html>\n"
    )


def _meta(folder: Path, extra: str | None) -> str:
    more = f" &middot; {_e(extra)}" if extra else ""
    return f'<p class="meta">{_e(folder)} &middot; phenoskel {_e(__version__)}{more}</p>'


def _view_note(run: Run, points: int) -> str:
    whole = "; the skeleton is whole" if any(layer.kind == "segments" for layer in run.layers) else ""
    return (f'<p class="note">Clouds subsampled to at most {points} points in all{whole}. '
            "Drag to turn, scroll to zoom; click a legend entry to hide it.</p>")


def _asset(name: str) -> str:
    return resources.files("phenoskel.report").joinpath(name).read_text(encoding="utf-8")


def _plotly_js() -> str:
    """plotly.js from the plotly package (its offline bundle), so the page needs no network."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs().replace("</script", "<\\/script")


# --- values ---------------------------------------------------------------------------------

def _anchor(scan: str) -> str:
    return "scan-" + safe_output_name(scan)


def _json(value) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _present(value) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value)) and value != ""


def _text(value) -> str:
    if not _present(value):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value.is_integer() and abs(value) < 1e15:
            return str(int(value))
        return f"{value:.1f}" if abs(value) >= 1000 else f"{value:.4g}"
    return str(value)


def _sort_value(value) -> str:
    return f' data-v="{float(value)!r}"' if _number(value) else ""


def _median(values: list) -> float | None:
    numbers = sorted(float(v) for v in values if _number(v))
    if not numbers:
        return None
    middle = len(numbers) // 2
    return numbers[middle] if len(numbers) % 2 else (numbers[middle - 1] + numbers[middle]) / 2
