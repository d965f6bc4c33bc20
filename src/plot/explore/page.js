// aurora explore: the page's program. Plain JavaScript, no library, no request: the data is
// the JSON element above (typed arrays in base64), the page's state is the one object
// `state`, and each view is drawn as a function of it. `window.explorer` holds the hooks
// the browser tests call.
(function () {
  "use strict";
  var started = performance.now();
  var DATA = JSON.parse(document.getElementById("aurora-data").textContent);
  var parsed = performance.now();
  var DPR = window.devicePixelRatio || 1;
  var SCATTER = 440; // CSS pixels per side of a scatter
  var MARGIN = { left: 56, right: 10, top: 8, bottom: 40 };
  var HIT_RADIUS = 6; // pixels within which a point answers the mouse
  var NEIGHBOURS = 6;

  // ---- decoding (lazy: each array is decoded the first time it is read) ----
  function bytes(b64) {
    if (Uint8Array.fromBase64) return Uint8Array.fromBase64(b64);
    var s = atob(b64), n = s.length, out = new Uint8Array(n);
    for (var i = 0; i < n; i++) out[i] = s.charCodeAt(i);
    return out;
  }
  function f32(b64) { var b = bytes(b64); return new Float32Array(b.buffer, 0, b.length >> 2); }
  function u32(b64) { var b = bytes(b64); return new Uint32Array(b.buffer, 0, b.length >> 2); }
  var cache = new Map();
  function decoded(owner, key, decode) {
    var slot = cache.get(owner);
    if (!slot) { slot = {}; cache.set(owner, slot); }
    if (!(key in slot)) slot[key] = owner[key] == null ? null : decode(owner[key]);
    return slot[key];
  }

  var sensory = DATA.sensory;
  var valuesPer = sensory.steps * sensory.channels;
  function channelOf(i) {
    return sensory.layout === "interleaved" ? i % sensory.channels : Math.floor(i / sensory.steps);
  }
  function indexOf(step, channel) {
    return sensory.layout === "interleaved" ? step * sensory.channels + channel : channel * sensory.steps + step;
  }
  // The trajectories and reconstructions come in a second element after this program
  // (`BulkData` in mod.rs), which `explorer.receive()` reads once the browser reaches it.
  var bulkArrived;
  var bulk = new Promise(function (resolve) { bulkArrived = resolve; });
  function receive() {
    var b = JSON.parse(document.getElementById("aurora-bulk").textContent);
    DATA.trajectories = b.trajectories;
    DATA.snapshots.forEach(function (s, i) { s.reconstruction = b.reconstructions[i]; });
    timing.received_ms = performance.now();
    bulkArrived();
  }
  function trajectoriesReady() { return bulk.then(function () { return unpacking(DATA.trajectories); }); }
  function reconstructionReady(s) { return bulk.then(function () { return unpacking(s.reconstruction); }); }

  // Quantised trajectories `q` (`Quantised` in mod.rs) as u16 in the task's layout, once
  // inflated (asynchronously, by the browser's own zlib) and summed back from their
  // differences; a promise, made once per `q`, that sets `q.unpacked`.
  var unpacks = new Map();
  function unpacking(q) {
    if (!q) return Promise.resolve();
    if (unpacks.has(q)) return unpacks.get(q);
    var stream = new Blob([bytes(q.deltas)]).stream().pipeThrough(new DecompressionStream("deflate"));
    var promise = new Response(stream).arrayBuffer().then(function (buffer) {
      var planes = new Uint8Array(buffer), n = q.count, out = new Uint16Array(n), at = 0;
      var steps = sensory.steps, channels = sensory.channels, interleaved = sensory.layout === "interleaved";
      if (planes.length !== 2 * n) throw new Error("damaged trajectories: " + planes.length + " bytes for " + n + " values");
      for (var base = 0; base < n; base += valuesPer) {
        for (var c = 0; c < channels; c++) {
          var v = 0, i = interleaved ? base + c : base + c * steps, stride = interleaved ? channels : 1;
          for (var t = 0; t < steps; t++, at++, i += stride) {
            v = (v + (planes[at] | planes[n + at] << 8)) & 0xffff;
            out[i] = v;
          }
        }
      }
      q.unpacked = out;
    });
    unpacks.set(q, promise);
    return promise;
  }
  // Row `row` of quantised trajectories `q`, in raw units.
  function dequantised(q, row) {
    var values = q.unpacked, out = new Float64Array(valuesPer);
    for (var i = 0; i < valuesPer; i++) {
      var c = channelOf(i);
      out[i] = q.lo[c] + (values[row * valuesPer + i] / 65535) * (q.hi[c] - q.lo[c]);
    }
    return out;
  }

  function snapshotArrays(s) {
    return {
      genotype: decoded(s, "genotype", u32),
      gt: decoded(s, "ground_truth", f32),
      bd: decoded(s, "descriptor", f32),
      curiosity: decoded(s, "curiosity", f32),
      fitness: decoded(s, "fitness", f32),
      rank: decoded(s, "rank_colour", bytes),
      rmse: decoded(s, "reconstruction_rmse", f32),
    };
  }

  // ---- state: everything the drawing reads ----
  var state = {
    snapshot: DATA.snapshots.length - 1,
    colouring: "rank",
    hover: -1, // row of the current snapshot under the mouse, in either view
    member: -1, // row whose story the panel shows
    neighbours: [],
    selected: null, // Uint8Array mask over the snapshot's rows, or null
    brush: null, // {view, x0, y0, x1, y1} while dragging
  };

  // ---- colours ----
  var viridis = bytes(DATA.viridis);
  function rgba(r, g, b) { return (255 << 24 | b << 16 | g << 8 | r) >>> 0; }
  function valueColours(values) {
    var n = values.length, lo = Infinity, hi = -Infinity, out = new Uint32Array(n);
    for (var i = 0; i < n; i++) { var v = values[i]; if (isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; } }
    for (var j = 0; j < n; j++) {
      var w = values[j];
      if (!isFinite(w)) { out[j] = rgba(160, 160, 160); continue; }
      var k = hi > lo ? Math.round(255 * (w - lo) / (hi - lo)) : 255;
      out[j] = rgba(viridis[3 * k], viridis[3 * k + 1], viridis[3 * k + 2]);
    }
    return { colours: out, lo: lo, hi: hi };
  }
  var colourCache = new Map();
  function colours() {
    var key = state.snapshot + ":" + state.colouring, found = colourCache.get(key);
    if (found) return found;
    var a = snapshotArrays(DATA.snapshots[state.snapshot]), n = a.genotype.length;
    if (state.colouring === "rank") {
      var out = new Uint32Array(n);
      for (var i = 0; i < n; i++) out[i] = rgba(a.rank[3 * i], a.rank[3 * i + 1], a.rank[3 * i + 2]);
      found = { colours: out };
    } else {
      found = valueColours(state.colouring === "fitness" ? a.fitness : a.curiosity);
    }
    colourCache.set(key, found);
    return found;
  }

  // ---- number formatting and axes ----
  function fmt(v) {
    if (!isFinite(v)) return String(v);
    var a = Math.abs(v);
    return a !== 0 && (a >= 1e5 || a < 1e-3) ? v.toExponential(3) : String(+v.toPrecision(5));
  }
  function ticks(lo, hi, count) {
    var span = hi - lo;
    if (!(span > 0)) return [lo];
    var step = Math.pow(10, Math.floor(Math.log10(span / count)));
    var m = span / count / step;
    step *= m >= 5 ? 5 : m >= 2 ? 2 : 1;
    var out = [];
    for (var t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(Math.abs(t) < step * 1e-9 ? 0 : t);
    return out;
  }
  function padded(lo, hi) {
    if (!(hi > lo)) { lo -= 0.5; hi += 0.5; }
    var pad = 0.03 * (hi - lo);
    return [lo - pad, hi + pad];
  }
  function sizeCanvas(canvas, w, h) {
    canvas.width = Math.round(w * DPR);
    canvas.height = Math.round(h * DPR);
    canvas.style.width = w + "px";
    canvas.style.height = h + "px";
    var ctx = canvas.getContext("2d");
    ctx.setTransform(DPR, 0, 0, DPR, 0, 0);
    return ctx;
  }
  // A frame with ticks and labels around the plot area of `ctx` (CSS pixels).
  function axes(ctx, w, h, m, xr, yr, xLabel, yLabel) {
    var pw = w - m.left - m.right, ph = h - m.top - m.bottom;
    ctx.strokeStyle = "#333"; ctx.lineWidth = 1; ctx.fillStyle = "#333";
    ctx.strokeRect(m.left + 0.5, m.top + 0.5, pw, ph);
    ctx.font = "11px 'Liberation Sans', Arial, sans-serif";
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    ticks(xr[0], xr[1], 5).forEach(function (t) {
      var x = m.left + (t - xr[0]) / (xr[1] - xr[0]) * pw;
      ctx.fillRect(x, m.top + ph, 1, 4);
      ctx.fillText(fmt(t), x, m.top + ph + 5);
    });
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    ticks(yr[0], yr[1], 5).forEach(function (t) {
      var y = m.top + ph - (t - yr[0]) / (yr[1] - yr[0]) * ph;
      ctx.fillRect(m.left - 4, y, 4, 1);
      ctx.fillText(fmt(t), m.left - 6, y);
    });
    ctx.textAlign = "center"; ctx.textBaseline = "bottom";
    ctx.fillText(xLabel, m.left + pw / 2, h - 2);
    ctx.save(); ctx.translate(11, m.top + ph / 2); ctx.rotate(-Math.PI / 2);
    ctx.textBaseline = "middle"; ctx.fillText(yLabel, 0, 0); ctx.restore();
  }

  // ---- the two scatters ----
  function Scatter(name) {
    this.name = name;
    this.base = document.getElementById(name + "-scatter");
    this.overlay = document.getElementById(name + "-overlay");
    document.getElementById(name + "-plot").style.cssText = "width:" + SCATTER + "px;height:" + SCATTER + "px";
    this.ctx = sizeCanvas(this.base, SCATTER, SCATTER);
    this.octx = sizeCanvas(this.overlay, SCATTER, SCATTER);
    this.px = new Float32Array(0); this.py = new Float32Array(0);
    this.drawn = 0;
    listen(this);
  }
  // Points (x, y) of the snapshot's rows, in ranges xr, yr: their pixels and the hit grid.
  Scatter.prototype.place = function (xs, ys, xr, yr, labels) {
    var n = xs.length, pw = SCATTER - MARGIN.left - MARGIN.right, ph = SCATTER - MARGIN.top - MARGIN.bottom;
    this.xr = xr; this.yr = yr; this.labels = labels;
    this.px = new Float32Array(n); this.py = new Float32Array(n);
    for (var i = 0; i < n; i++) {
      this.px[i] = MARGIN.left + (xs[i] - xr[0]) / (xr[1] - xr[0]) * pw;
      this.py[i] = MARGIN.top + ph - (ys[i] - yr[0]) / (yr[1] - yr[0]) * ph;
    }
    // A uniform grid of cells of HIT_RADIUS pixels, as counting-sorted lists of rows.
    var cols = Math.ceil(SCATTER / HIT_RADIUS), cells = cols * cols;
    var start = new Int32Array(cells + 1), items = new Int32Array(n), cell = new Int32Array(n);
    for (var j = 0; j < n; j++) {
      var cx = Math.floor(this.px[j] / HIT_RADIUS), cy = Math.floor(this.py[j] / HIT_RADIUS);
      cell[j] = cx >= 0 && cy >= 0 && cx < cols && cy < cols && isFinite(this.px[j] + this.py[j]) ? cy * cols + cx : -1;
      if (cell[j] >= 0) start[cell[j] + 1]++;
    }
    for (var c = 0; c < cells; c++) start[c + 1] += start[c];
    var fill = start.slice(0, cells);
    for (var k = 0; k < n; k++) if (cell[k] >= 0) items[fill[cell[k]]++] = k;
    this.grid = { cols: cols, start: start, items: items };
  };
  // The row nearest pixel (x, y) within HIT_RADIUS (the later one on a tie: it is drawn on top).
  Scatter.prototype.hit = function (x, y) {
    var g = this.grid, best = -1, bestD = HIT_RADIUS * HIT_RADIUS;
    var cx = Math.floor(x / HIT_RADIUS), cy = Math.floor(y / HIT_RADIUS);
    for (var j = cy - 1; j <= cy + 1; j++) {
      for (var i = cx - 1; i <= cx + 1; i++) {
        if (i < 0 || j < 0 || i >= g.cols || j >= g.cols) continue;
        var c = j * g.cols + i;
        for (var p = g.start[c]; p < g.start[c + 1]; p++) {
          var r = g.items[p], dx = this.px[r] - x, dy = this.py[r] - y, d = dx * dx + dy * dy;
          if (d < bestD || (d === bestD && r > best)) { bestD = d; best = r; }
        }
      }
    }
    return best;
  };
  Scatter.prototype.draw = function () {
    var w = this.base.width, h = this.base.height, image = this.ctx.createImageData(w, h);
    var pixels = new Uint32Array(image.data.buffer), n = this.px.length;
    pixels.fill(0xffffffff);
    var c = colours().colours, size = Math.max(1, Math.round((n > 2000 ? 3 : 4) * DPR)), half = size >> 1;
    var grey = rgba(215, 215, 215), sel = state.selected, drawn = 0;
    var x0 = Math.floor(MARGIN.left * DPR), y0 = Math.floor(MARGIN.top * DPR);
    var x1 = Math.ceil((SCATTER - MARGIN.right) * DPR), y1 = Math.ceil((SCATTER - MARGIN.bottom) * DPR);
    // Unselected members first (grey while a selection stands), then the selection on top.
    for (var pass = 0; pass < (sel ? 2 : 1); pass++) {
      for (var i = 0; i < n; i++) {
        if (sel && (sel[i] === 1) !== (pass === 1)) continue;
        var px = Math.round(this.px[i] * DPR) - half, py = Math.round(this.py[i] * DPR) - half;
        if (!(px + size > x0 && py + size > y0 && px < x1 && py < y1)) continue;
        var colour = sel && pass === 0 ? grey : c[i];
        for (var y = Math.max(py, y0); y < Math.min(py + size, y1); y++) {
          var row = y * w;
          for (var x = Math.max(px, x0); x < Math.min(px + size, x1); x++) pixels[row + x] = colour;
        }
        drawn++;
      }
    }
    this.ctx.putImageData(image, 0, 0);
    axes(this.ctx, SCATTER, SCATTER, MARGIN, this.xr, this.yr, this.labels[0], this.labels[1]);
    this.drawn = drawn;
    this.base.setAttribute("data-count", String(drawn));
  };
  function ring(ctx, x, y, r, colour, width) {
    ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI);
    ctx.lineWidth = width; ctx.strokeStyle = colour; ctx.stroke();
  }
  Scatter.prototype.drawOverlay = function () {
    var ctx = this.octx, self = this;
    ctx.clearRect(0, 0, SCATTER, SCATTER);
    state.neighbours.forEach(function (r) { ring(ctx, self.px[r], self.py[r], 5, "#e07b00", 2); });
    if (state.member >= 0) {
      ring(ctx, this.px[state.member], this.py[state.member], 7, "#fff", 4);
      ring(ctx, this.px[state.member], this.py[state.member], 7, "#d00000", 2);
    }
    if (state.hover >= 0) {
      ring(ctx, this.px[state.hover], this.py[state.hover], 6, "#fff", 4);
      ring(ctx, this.px[state.hover], this.py[state.hover], 6, "#000", 2);
    }
    var b = state.brush;
    if (b && b.view === this.name) {
      ctx.setLineDash([4, 3]); ctx.lineWidth = 1; ctx.strokeStyle = "#000";
      ctx.strokeRect(Math.min(b.x0, b.x1) + 0.5, Math.min(b.y0, b.y1) + 0.5, Math.abs(b.x1 - b.x0), Math.abs(b.y1 - b.y0));
      ctx.setLineDash([]);
    }
    this.base.setAttribute("data-highlight", state.hover >= 0 ? String(state.hover) : "");
  };

  // ---- mouse: hover, click, box selection, linked across the views ----
  function listen(view) {
    var o = view.overlay, down = null;
    function at(e) { var r = o.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; }
    o.addEventListener("mousedown", function (e) { down = at(e); });
    o.addEventListener("mousemove", function (e) {
      var t0 = performance.now(), p = at(e);
      if (down && (Math.abs(p[0] - down[0]) > 3 || Math.abs(p[1] - down[1]) > 3)) {
        state.brush = { view: view.name, x0: down[0], y0: down[1], x1: p[0], y1: p[1] };
        drawOverlays();
      } else {
        var h = view.hit(p[0], p[1]);
        if (h !== state.hover) { state.hover = h; drawOverlays(); tooltip(); }
      }
      timing.hover_ms = performance.now() - t0;
    });
    o.addEventListener("mouseleave", function () {
      if (state.hover >= 0 && !down) { state.hover = -1; drawOverlays(); tooltip(); }
    });
    window.addEventListener("mouseup", function (e) {
      if (!down) return;
      var b = state.brush;
      down = null;
      if (b && b.view === view.name) {
        state.brush = null;
        select(view, b);
      } else if (e.target === o) {
        var p = at(e), h = view.hit(p[0], p[1]);
        if (h >= 0) showMember(h);
      }
    });
  }
  function select(view, b) {
    var n = view.px.length, mask = new Uint8Array(n), count = 0;
    var xa = Math.min(b.x0, b.x1), xb = Math.max(b.x0, b.x1), ya = Math.min(b.y0, b.y1), yb = Math.max(b.y0, b.y1);
    for (var i = 0; i < n; i++) {
      if (view.px[i] >= xa && view.px[i] <= xb && view.py[i] >= ya && view.py[i] <= yb) { mask[i] = 1; count++; }
    }
    state.selected = mask;
    redraw();
    document.getElementById("selection-info").textContent = count + " of " + n + " members selected in the " + (view.name === "gt" ? "ground-truth" : "latent") + " view; shown in colour in both.";
    document.getElementById("selection-info").setAttribute("data-count", String(count));
  }
  function tooltip() {
    var caption = document.getElementById("selection-info");
    if (state.hover < 0 || state.selected) return;
    var a = snapshotArrays(DATA.snapshots[state.snapshot]), r = state.hover;
    caption.textContent = "member " + r + ": ground truth (" + fmt(a.gt[2 * r]) + ", " + fmt(a.gt[2 * r + 1]) + "), curiosity " + fmt(a.curiosity[r]) +
      (a.fitness ? ", fitness " + fmt(a.fitness[r]) : "") + "; click for its story";
  }

  var views = {};
  function drawOverlays() { views.gt.drawOverlay(); views.latent.drawOverlay(); }
  function redraw() { views.gt.draw(); views.latent.draw(); drawOverlays(); }

  // The snapshot's points in both views (the latent view's ranges are the snapshot's own:
  // each training rescales the latent space).
  function placeSnapshot() {
    var s = DATA.snapshots[state.snapshot], a = snapshotArrays(s), n = s.size, d = s.descriptor_dim;
    var gx = new Float32Array(n), gy = new Float32Array(n), lx = new Float32Array(n), ly = new Float32Array(n);
    var lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    for (var i = 0; i < n; i++) {
      gx[i] = a.gt[2 * i]; gy[i] = a.gt[2 * i + 1];
      lx[i] = a.bd[d * i]; ly[i] = d > 1 ? a.bd[d * i + 1] : 0;
      if (isFinite(lx[i])) { lo[0] = Math.min(lo[0], lx[i]); hi[0] = Math.max(hi[0], lx[i]); }
      if (isFinite(ly[i])) { lo[1] = Math.min(lo[1], ly[i]); hi[1] = Math.max(hi[1], ly[i]); }
    }
    views.gt.place(gx, gy, padded(DATA.ground_truth.x[0], DATA.ground_truth.x[1]), padded(DATA.ground_truth.y[0], DATA.ground_truth.y[1]), DATA.ground_truth.labels);
    views.latent.place(lx, ly, padded(lo[0], hi[0]), padded(lo[1], hi[1]), ["bd0", d > 1 ? "bd1" : "(one dimension)"]);
  }

  function setSnapshot(index) {
    state.snapshot = index;
    state.hover = -1; state.member = -1; state.neighbours = []; state.selected = null;
    var s = DATA.snapshots[index];
    var label = "generation " + s.generation + (s.last ? " (final)" : "") + ": " + s.size + " members";
    var gl = document.getElementById("generation-label");
    gl.textContent = label;
    gl.setAttribute("data-size", String(s.size));
    gl.setAttribute("data-generation", String(s.generation));
    document.getElementById("generation").value = String(index);
    document.getElementById("latent-caption").textContent = latentCaption(s);
    document.getElementById("selection-info").textContent = "Drag a box in either view to select; click a point for its story.";
    document.getElementById("selection-info").removeAttribute("data-count");
    placeSnapshot();
    redraw();
    reconstructionReady(s);
    colourKey();
    drawCurves();
    var panel = document.getElementById("trajectory-panel");
    panel.hidden = true; panel.removeAttribute("data-id");
  }
  function latentCaption(s) {
    var d = s.descriptor_dim;
    var what = DATA.run.variant === "handcoded" ? "Descriptor (the ground truth itself: handcoded)" :
      DATA.run.variant === "genotype" ? "Descriptor (the genes: genotype)" : "Latent space";
    return what + (d > 2 ? ", dimensions 1-2 of " + d : "");
  }
  function colourKey() {
    var key = document.getElementById("colour-key");
    if (state.colouring === "rank") {
      key.textContent = "Colour: rank of the ground truth's distance from the origin (Turbo, blue nearest, red farthest), as in the run's figures.";
    } else {
      var c = colours();
      key.textContent = "Colour: " + state.colouring + " on the Viridis map, from " + fmt(c.lo) + " (purple) to " + fmt(c.hi) + " (yellow).";
    }
  }

  // ---- metric curves, the chosen generation marked ----
  var CURVE_W = 330, CURVE_H = 180, CURVE_MARGIN = { left: 56, right: 8, top: 32, bottom: 30 };
  var LINE_COLOURS = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f"];
  function curveGroups() {
    var by = {};
    DATA.metrics.forEach(function (m) { by[m.column] = m; });
    var groups = [], used = {};
    function group(title, columns) {
      var lines = columns.filter(function (c) { return by[c]; }).map(function (c) { used[c] = true; return by[c]; });
      if (lines.length) groups.push({ title: title, lines: lines });
    }
    group("KLC to the reference", ["klc_x", "klc_y", "klc_mean"]);
    group("Fitness", ["max_fitness", "mean_fitness", "grid_mean_fitness"]);
    DATA.metrics.forEach(function (m) { if (!used[m.column]) groups.push({ title: m.label, lines: [m] }); });
    // Repertoire size first, as the figures list it.
    groups.sort(function (a, b) { return (b.lines[0].column === "size") - (a.lines[0].column === "size"); });
    return groups;
  }
  var groups = null;
  function drawCurves() {
    var box = document.getElementById("curves"), generation = DATA.snapshots[state.snapshot].generation;
    box.setAttribute("data-generation", String(generation));
    if (!groups) {
      groups = curveGroups();
      if (!groups.length) box.textContent = "No metrics.csv yet: the run writes it every 100 generations.";
      groups.forEach(function (g, i) {
        var canvas = document.createElement("canvas");
        canvas.id = "curve-" + g.lines[0].column;
        box.appendChild(canvas);
        g.ctx = sizeCanvas(canvas, CURVE_W, CURVE_H);
        g.data = g.lines.map(function (l) { return { x: decoded(l, "generation", u32), y: decoded(l, "value", f32), label: l.label }; });
        var xr = [Infinity, -Infinity], yr = [Infinity, -Infinity];
        g.data.forEach(function (d) {
          for (var k = 0; k < d.x.length; k++) {
            xr[0] = Math.min(xr[0], d.x[k]); xr[1] = Math.max(xr[1], d.x[k]);
            if (isFinite(d.y[k])) { yr[0] = Math.min(yr[0], d.y[k]); yr[1] = Math.max(yr[1], d.y[k]); }
          }
        });
        g.xr = padded(Math.min(xr[0], 0), xr[1]); g.yr = padded(yr[0], yr[1]);
        g.index = i;
      });
    }
    groups.forEach(function (g) {
      var ctx = g.ctx, m = CURVE_MARGIN, pw = CURVE_W - m.left - m.right, ph = CURVE_H - m.top - m.bottom;
      ctx.clearRect(0, 0, CURVE_W, CURVE_H);
      ctx.save(); ctx.beginPath(); ctx.rect(m.left, m.top, pw, ph); ctx.clip();
      var values = [];
      g.data.forEach(function (d, i) {
        ctx.beginPath();
        for (var k = 0; k < d.x.length; k++) {
          var x = m.left + (d.x[k] - g.xr[0]) / (g.xr[1] - g.xr[0]) * pw;
          var y = m.top + ph - (d.y[k] - g.yr[0]) / (g.yr[1] - g.yr[0]) * ph;
          if (k === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
        }
        ctx.strokeStyle = LINE_COLOURS[i % LINE_COLOURS.length]; ctx.lineWidth = 1.3; ctx.stroke();
        // The value at the chosen generation: the last row at or before it.
        var at = -1;
        for (var j = 0; j < d.x.length && d.x[j] <= generation; j++) at = j;
        if (at >= 0) values.push([(g.data.length > 1 ? g.lines[i].column + " " : "") + fmt(d.y[at]), LINE_COLOURS[i % LINE_COLOURS.length]]);
      });
      var gx = m.left + (generation - g.xr[0]) / (g.xr[1] - g.xr[0]) * pw;
      ctx.strokeStyle = "#d00000"; ctx.lineWidth = 1.5; ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.moveTo(gx, m.top); ctx.lineTo(gx, m.top + ph); ctx.stroke(); ctx.setLineDash([]);
      ctx.restore();
      axes(ctx, CURVE_W, CURVE_H, m, g.xr, g.yr, "Generation", "");
      ctx.textAlign = "left"; ctx.textBaseline = "top"; ctx.fillStyle = "#222";
      ctx.font = "bold 11px 'Liberation Sans', Arial, sans-serif";
      ctx.fillText(g.title, m.left, 3);
      // The values at the marked generation, under the title in their lines' colours.
      ctx.font = "11px 'Liberation Sans', Arial, sans-serif";
      var x = m.left;
      values.forEach(function (v) { ctx.fillStyle = v[1]; ctx.fillText(v[0], x, 16); x += ctx.measureText(v[0]).width + 10; });
    });
  }

  // ---- a member's story ----
  function trajectoryOf(row) {
    var s = DATA.snapshots[state.snapshot], g = snapshotArrays(s).genotype[row];
    return dequantised(DATA.trajectories, g);
  }
  function reconstructionOf(row) {
    var s = DATA.snapshots[state.snapshot];
    return s.reconstruction ? dequantised(s.reconstruction, row) : null;
  }
  function genesOf(row) {
    var s = DATA.snapshots[state.snapshot], g = snapshotArrays(s).genotype[row], genes = decoded(DATA, "genes", f32);
    return Array.prototype.slice.call(genes, g * DATA.gene_count, (g + 1) * DATA.gene_count);
  }
  // Channel c's range over all trajectories and reconstructions of the page (how an image's
  // values map onto colours).
  function channelRange(c) {
    var lo = DATA.trajectories.lo[c], hi = DATA.trajectories.hi[c];
    DATA.snapshots.forEach(function (s) {
      if (s.reconstruction) { lo = Math.min(lo, s.reconstruction.lo[c]); hi = Math.max(hi, s.reconstruction.hi[c]); }
    });
    return [lo, hi];
  }
  // Channel c's range over one trajectory and its reconstruction (a plot's axis).
  function ownRange(c, values, rebuilt) {
    var lo = Infinity, hi = -Infinity;
    [values, rebuilt].forEach(function (v) {
      if (!v) return;
      for (var t = 0; t < sensory.steps; t++) { var x = v[indexOf(t, c)]; if (isFinite(x)) { lo = Math.min(lo, x); hi = Math.max(hi, x); } }
    });
    return padded(lo, hi);
  }
  // How an image channel's values become bytes: values in [0, 1] (the maze's camera) or in
  // [0, 255] as they are, other ranges stretched over the page's range of the channel.
  function byteMaps() {
    var maps = [];
    for (var ch = 0; ch < sensory.channels; ch++) {
      maps.push((function (c) {
        var lo = DATA.trajectories.lo[c], hi = DATA.trajectories.hi[c], r = channelRange(c);
        if (lo >= 0 && hi <= 1) return function (x) { return 255 * x; };
        if (lo >= 0 && hi <= 255) return function (x) { return x; };
        return function (x) { return 255 * (x - r[0]) / (r[1] - r[0] || 1); };
      })(ch));
    }
    return maps;
  }
  // Draws a trajectory (solid) and its reconstruction (dashed) into a new canvas; an image
  // and its reconstruction side by side.
  function trajectoryCanvas(values, rebuilt, w, h, small) {
    var canvas = document.createElement("canvas"), ctx = sizeCanvas(canvas, w, h);
    if (sensory.layout === "image") {
      var toByte = byteMaps(), side = small ? 1 : 2, iw = sensory.width, ih = sensory.height;
      [values, rebuilt].forEach(function (v, k) {
        if (!v) return;
        var img = ctx.createImageData(iw, ih);
        for (var p = 0; p < iw * ih; p++) {
          for (var c = 0; c < 3; c++) {
            var ch = Math.min(c, sensory.channels - 1), x = v[ch * sensory.steps + p];
            var byte = toByte[ch](x);
            img.data[4 * p + c] = Math.max(0, Math.min(255, Math.round(byte)));
          }
          img.data[4 * p + 3] = 255;
        }
        var tmp = document.createElement("canvas"); tmp.width = iw; tmp.height = ih;
        tmp.getContext("2d").putImageData(img, 0, 0);
        ctx.imageSmoothingEnabled = false;
        ctx.drawImage(tmp, k * (iw * side + 6), 0, iw * side, ih * side);
      });
      return canvas;
    }
    var m = small ? { left: 4, right: 4, top: 4, bottom: 4 } : { left: 50, right: 8, top: 8, bottom: 34 };
    var pw = w - m.left - m.right, ph = h - m.top - m.bottom, two = sensory.channels >= 2;
    var xr = two ? ownRange(0, values, rebuilt) : padded(0, sensory.steps - 1), yr = ownRange(two ? 1 : 0, values, rebuilt);
    function point(v, t) {
      var x = two ? v[indexOf(t, 0)] : t, y = v[indexOf(t, two ? 1 : 0)];
      return [m.left + (x - xr[0]) / (xr[1] - xr[0]) * pw, m.top + ph - (y - yr[0]) / (yr[1] - yr[0]) * ph];
    }
    function line(v, colour, dash) {
      ctx.beginPath();
      for (var t = 0; t < sensory.steps; t++) { var p = point(v, t); if (t === 0) ctx.moveTo(p[0], p[1]); else ctx.lineTo(p[0], p[1]); }
      ctx.setLineDash(dash); ctx.strokeStyle = colour; ctx.lineWidth = small ? 1.2 : 1.6; ctx.stroke(); ctx.setLineDash([]);
      if (!small) {
        ctx.fillStyle = colour;
        for (var s = 0; s < sensory.steps; s++) { var q = point(v, s); ctx.fillRect(q[0] - 1, q[1] - 1, 2, 2); }
      }
    }
    if (rebuilt) line(rebuilt, "#f28e2b", [5, 3]);
    line(values, "#1f4e9a", []);
    if (small) { ctx.strokeStyle = "#bbb"; ctx.strokeRect(0.5, 0.5, w - 1, h - 1); }
    else axes(ctx, w, h, m, xr, yr, two ? "channel 0 (x)" : "step", two ? "channel 1 (y)" : "channel 0");
    return canvas;
  }
  function nearestInLatent(row, k) {
    var s = DATA.snapshots[state.snapshot], a = snapshotArrays(s), d = s.descriptor_dim, n = s.size, best = [];
    for (var i = 0; i < n; i++) {
      if (i === row) continue;
      var dist = 0;
      for (var j = 0; j < d; j++) { var e = a.bd[d * i + j] - a.bd[d * row + j]; dist += e * e; }
      if (best.length < k || dist < best[best.length - 1][1]) {
        best.push([i, dist]);
        best.sort(function (x, y) { return x[1] - y[1]; });
        if (best.length > k) best.pop();
      }
    }
    return best.map(function (b) { return [b[0], Math.sqrt(b[1])]; });
  }
  function modelNote(s) {
    if (s.model_generation != null) return "Reconstruction (dashed, orange) by model-" + s.model_generation + ".json, the encoder in force at generation " + s.generation + ".";
    if (DATA.run.variant === "handcoded") return "No encoder: the handcoded variant's descriptor is the ground truth, so nothing is reconstructed.";
    if (DATA.run.variant === "genotype") return "No encoder: the genotype variant's descriptor is the genes, so nothing is reconstructed.";
    return "No model saved at or before generation " + s.generation + " (no model-<G>.json with G \u2264 " + s.generation + "), so no reconstruction.";
  }
  function valueRow(table, key, value, name) {
    var tr = table.insertRow(), k = tr.insertCell(), v = tr.insertCell();
    k.className = "key"; k.textContent = key;
    v.textContent = Array.isArray(value) ? value.map(fmt).join(", ") : typeof value === "number" ? fmt(value) : value;
    if (name) { v.setAttribute("data-field", name); v.setAttribute("data-value", JSON.stringify(value)); }
  }
  // Shows row `row`'s story once its trajectories are unpacked (at once when they are).
  function showMember(row) {
    var shown = state.snapshot, t0 = performance.now();
    return Promise.all([trajectoriesReady(), reconstructionReady(DATA.snapshots[shown])]).then(function () {
      if (state.snapshot === shown) story(row, t0);
    }).catch(function (e) {
      document.getElementById("status").textContent = "The page's trajectories cannot be read: " + e;
      console.error(e);
    });
  }
  function story(row, t0) {
    var s = DATA.snapshots[state.snapshot], a = snapshotArrays(s), d = s.descriptor_dim;
    state.member = row;
    var near = nearestInLatent(row, NEIGHBOURS);
    state.neighbours = near.map(function (x) { return x[0]; });
    drawOverlays();
    var panel = document.getElementById("trajectory-panel");
    panel.textContent = "";
    var h = document.createElement("h2");
    h.style.cssText = "font-size:15px;margin:0";
    h.textContent = "Member " + row + " of " + s.file + " (generation " + s.generation + ")";
    panel.appendChild(h);
    var table = document.createElement("table");
    valueRow(table, "genes", genesOf(row), "genes");
    valueRow(table, "ground truth", [a.gt[2 * row], a.gt[2 * row + 1]], "ground_truth");
    valueRow(table, "descriptor", Array.prototype.slice.call(a.bd, d * row, d * row + d), "descriptor");
    valueRow(table, "curiosity", a.curiosity[row], "curiosity");
    if (a.fitness) valueRow(table, "fitness", a.fitness[row], "fitness");
    if (a.rmse) valueRow(table, "reconstruction RMSE", a.rmse[row], "rmse");
    panel.appendChild(table);
    var source = document.createElement("div");
    source.className = "note";
    var image = sensory.layout === "image", what = image ? "Sensory image (left)" : "Trajectory (solid, blue)";
    source.textContent = what + (DATA.run.own_task ? ": the sensory data the run saved for this member. " :
      ": the task simulated again from the genes when the page was written. ") + modelNote(s).replace("(dashed, orange)", image ? "(right)" : "(dashed, orange)");
    panel.appendChild(source);
    var main = trajectoryCanvas(trajectoryOf(row), reconstructionOf(row), 390, sensory.layout === "image" ? 2 * sensory.height + 4 : 300, false);
    main.id = "trajectory";
    panel.appendChild(main);
    var title = document.createElement("div");
    title.style.cssText = "font-weight:bold;margin-top:6px";
    title.textContent = "Nearest in the latent space (all " + d + " dimensions; orange rings in the views)";
    panel.appendChild(title);
    var list = document.createElement("div");
    list.id = "neighbours";
    near.forEach(function (x) {
      var f = document.createElement("figure");
      f.setAttribute("data-id", String(x[0]));
      f.appendChild(trajectoryCanvas(trajectoryOf(x[0]), reconstructionOf(x[0]), 120, sensory.layout === "image" ? sensory.height + 2 : 90, true));
      var cap = document.createElement("figcaption");
      cap.style.fontWeight = "normal";
      cap.textContent = "member " + x[0] + ", distance " + fmt(x[1]);
      f.appendChild(cap);
      f.addEventListener("click", function () { showMember(x[0]); });
      list.appendChild(f);
    });
    panel.appendChild(list);
    panel.setAttribute("data-id", String(row));
    panel.setAttribute("data-generation", String(s.generation));
    panel.hidden = false;
    timing.member_ms = performance.now() - t0;
  }

  // ---- start ----
  var timing = {};
  function start() {
    var run = DATA.run, last = DATA.snapshots[DATA.snapshots.length - 1];
    document.title = "aurora explore: " + run.name;
    document.getElementById("title").textContent = run.name + " (" + run.task + ")";
    var status = document.getElementById("status");
    if (run.in_progress) {
      status.className = "progress";
      status.textContent = "Run in progress: the latest snapshot is generation " + last.generation +
        (run.metrics_generation != null ? "; metrics.csv reaches generation " + run.metrics_generation : "; no metrics.csv yet") +
        ". Write the page again later for more.";
    } else {
      status.textContent = "Complete at generation " + last.generation + "; " + DATA.snapshots.length + " snapshots.";
    }
    var slider = document.getElementById("generation");
    slider.max = String(DATA.snapshots.length - 1);
    slider.addEventListener("input", function () { setSnapshot(Number(slider.value)); });
    var select = document.getElementById("colouring");
    var options = [["rank", "ground-truth rank (as the figures)"], ["curiosity", "curiosity"]];
    if (DATA.snapshots.some(function (s) { return s.fitness != null; })) options.splice(1, 0, ["fitness", "fitness"]);
    options.forEach(function (o) { var e = document.createElement("option"); e.value = o[0]; e.textContent = o[1]; select.appendChild(e); });
    select.addEventListener("change", function () { state.colouring = select.value; redraw(); colourKey(); });
    document.getElementById("clear-selection").addEventListener("click", function () {
      state.selected = null; redraw();
      document.getElementById("selection-info").removeAttribute("data-count");
      document.getElementById("selection-info").textContent = "Selection cleared.";
    });
    views.gt = new Scatter("gt");
    views.latent = new Scatter("latent");
    setSnapshot(DATA.snapshots.length - 1);
    timing.ready_ms = performance.now();
    timing.script_ms = timing.ready_ms - started;
    timing.parse_ms = parsed - started;
    window.explorer.ready = true;
  }

  window.explorer = {
    ready: false,
    state: state,
    timing: timing,
    // Viewport coordinates (a mouse event's clientX, clientY) of row `row` of the shown
    // snapshot in view "gt" or "latent", from the view's own scales.
    pixelOf: function (view, row) {
      var v = views[view], r = v.overlay.getBoundingClientRect();
      return [r.left + v.px[row], r.top + v.py[row]];
    },
    // Points drawn in a view.
    count: function (view) { return views[view].drawn; },
    snapshots: function () { return DATA.snapshots.map(function (s) { return { generation: s.generation, size: s.size, last: s.last, file: s.file }; }); },
    setSnapshot: setSnapshot,
    showMember: showMember,
    // Row `row`'s trajectory and reconstruction, in the task's layout and raw units.
    // (promises, since the trajectories are unpacked asynchronously).
    trajectory: function (row) {
      return trajectoriesReady().then(function () { return Array.from(trajectoryOf(row)); });
    },
    reconstruction: function (row) {
      var s = DATA.snapshots[state.snapshot];
      return reconstructionReady(s).then(function () { var r = reconstructionOf(row); return r && Array.from(r); });
    },
    genes: genesOf,
    receive: receive,
  };
  start();
  // The trajectories are unpacked once they arrive, after the first drawing.
  trajectoriesReady().then(function () { timing.unpacked_ms = performance.now(); });
})();
