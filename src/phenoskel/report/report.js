// phenoskel report: sortable tables and the 3D views (plotly, inlined above).
// Marks for tests and timing: each plotted view gets data-plotted="1"; <html> gets
// data-ready-ms (performance.now() when the page has loaded and its first views are drawn)
// and data-plots (views drawn so far).
(function () {
  "use strict";
  var root = document.documentElement;
  var waiting = 0;
  var loaded = false;

  function ready() {
    if (loaded && waiting === 0 && !root.hasAttribute("data-ready-ms")) {
      root.setAttribute("data-ready-ms", performance.now().toFixed(1));
    }
  }

  // --- sortable tables: click a header; numbers sort as numbers (data-v), the rest as text ---
  function cellKey(row, column) {
    var cell = row.cells[column];
    if (!cell) return { n: NaN, t: "" };
    var v = cell.getAttribute("data-v");
    return { n: v === null || v === "" ? NaN : parseFloat(v), t: cell.textContent };
  }

  function sortTable(table, column, th) {
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    var descending = th.getAttribute("aria-sort") === "ascending";
    var sign = descending ? -1 : 1;
    rows.sort(function (a, b) {
      var x = cellKey(a, column), y = cellKey(b, column);
      var xn = !isNaN(x.n), yn = !isNaN(y.n);
      if (xn && yn) return sign * (x.n - y.n);
      if (xn !== yn) return xn ? -1 : 1; // missing values last, either way
      return sign * x.t.localeCompare(y.t, undefined, { numeric: true });
    });
    rows.forEach(function (r) { body.appendChild(r); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (c) { c.removeAttribute("aria-sort"); });
    th.setAttribute("aria-sort", descending ? "descending" : "ascending");
  }

  function makeSortable(table) {
    if (!table.tHead || !table.tBodies.length) return;
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, column) {
      th.addEventListener("click", function () { sortTable(table, column, th); });
      th.title = "sort";
    });
  }

  // --- 3D views ---
  var PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd"];

  function bytes(b64) {
    var text = atob(b64), out = new Uint8Array(text.length);
    for (var i = 0; i < text.length; i++) out[i] = text.charCodeAt(i);
    return out;
  }

  // The layers' arrays are zlib-compressed: inflate them all (the browser's own inflater)
  // and put the raw bytes back in place of the base64 text.
  function inflate(b64) {
    var stream = new Blob([bytes(b64)]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer();
  }

  function unpack(view) {
    var jobs = [];
    view.layers.forEach(function (layer) {
      ["xyz", "extra"].forEach(function (key) {
        if (layer[key]) jobs.push(inflate(layer[key]).then(function (buffer) { layer[key] = buffer; }));
      });
    });
    return Promise.all(jobs).then(function () { return view; });
  }

  function coordinates(layer, view) {
    var grid = new Int16Array(layer.xyz), n = grid.length / 3;
    var xyz = [new Array(n), new Array(n), new Array(n)];
    for (var i = 0; i < n; i++) {
      for (var k = 0; k < 3; k++) xyz[k][i] = view.origin[k] + grid[3 * i + k] * view.scale;
    }
    return xyz;
  }

  function pointsTrace(layer, view) {
    var xyz = coordinates(layer, view), color = layer.color;
    if (color === "rgb" && layer.extra) {
      var rgb = new Uint8Array(layer.extra);
      color = new Array(xyz[0].length);
      for (var i = 0; i < color.length; i++) color[i] = "rgb(" + rgb[3 * i] + "," + rgb[3 * i + 1] + "," + rgb[3 * i + 2] + ")";
    }
    return { type: "scatter3d", mode: "markers", name: layer.name + " (" + layer.n + ")", x: xyz[0], y: xyz[1], z: xyz[2],
             marker: { size: layer.size, color: color, line: { width: 0 } }, opacity: 0.7, hoverinfo: "skip" };
  }

  function segmentsTrace(layer, view) {
    var xyz = coordinates(layer, view), s = xyz[0].length / 2;
    var cluster = layer.extra ? new Uint16Array(layer.extra) : new Uint16Array(s);
    var x = new Array(3 * s), y = new Array(3 * s), z = new Array(3 * s), colors = new Array(3 * s);
    for (var i = 0; i < s; i++) {
      var c = PALETTE[cluster[i] % PALETTE.length];
      for (var e = 0; e < 2; e++) {
        x[3 * i + e] = xyz[0][2 * i + e]; y[3 * i + e] = xyz[1][2 * i + e]; z[3 * i + e] = xyz[2][2 * i + e];
        colors[3 * i + e] = c;
      }
      x[3 * i + 2] = null; y[3 * i + 2] = null; z[3 * i + 2] = null; colors[3 * i + 2] = c;
    }
    return { type: "scatter3d", mode: "lines", name: layer.name + " (" + s + " segments)", x: x, y: y, z: z,
             line: { width: layer.size, color: colors }, hoverinfo: "skip", connectgaps: false };
  }

  function draw(div) {
    if (div.hasAttribute("data-built")) return;
    div.setAttribute("data-built", "1");
    var layout = { margin: { l: 0, r: 0, t: 0, b: 0 }, showlegend: true, legend: { x: 0, y: 1 },
                   scene: { aspectmode: "data", xaxis: { title: "x (m)" }, yaxis: { title: "y (m)" }, zaxis: { title: "z (m)" } } };
    waiting += 1;
    unpack(JSON.parse(document.getElementById(div.getAttribute("data-view")).textContent)).then(function (view) {
      var traces = view.layers.map(function (layer) {
        return layer.kind === "segments" ? segmentsTrace(layer, view) : pointsTrace(layer, view);
      });
      return Plotly.newPlot(div, traces, layout, { displaylogo: false, responsive: true });
    }).then(function () {
      div.setAttribute("data-plotted", "1");
      root.setAttribute("data-plots", String(document.querySelectorAll("[data-plotted]").length));
    }).catch(function (error) {
      div.setAttribute("data-error", String(error));
      div.textContent = "The 3D view could not be drawn: " + error;
    }).then(function () { waiting -= 1; ready(); });
  }

  function drawInside(element) {
    Array.prototype.forEach.call(element.querySelectorAll(".view3d"), draw);
  }

  function openLinked() {
    var target = location.hash ? document.getElementById(decodeURIComponent(location.hash.slice(1))) : null;
    if (target && target.tagName === "DETAILS") {
      target.open = true;
      drawInside(target);
    }
  }

  document.addEventListener("DOMContentLoaded", function () {
    Array.prototype.forEach.call(document.querySelectorAll("table.sortable"), makeSortable);
    // A batch's scans draw their 3D view when opened; a link #scan-NAME opens that scan.
    Array.prototype.forEach.call(document.querySelectorAll("details.scan"), function (details) {
      details.addEventListener("toggle", function () { if (details.open) drawInside(details); });
    });
    openLinked();
    window.addEventListener("hashchange", openLinked);
    Array.prototype.forEach.call(document.querySelectorAll(".view3d[data-auto]"), draw);
  });
  window.addEventListener("load", function () { loaded = true; ready(); });
})();
