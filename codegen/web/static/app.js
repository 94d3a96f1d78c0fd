// mphub demo: rendering, input, panels and the track editor. Classic script (file:// safe).
// Physics: window.mphubPhysics (generated); simulation core: window.MphubSim (sim.js).
(function () {
  'use strict';
  const P = window.mphubPhysics, D = window.MPHUB_DATA, RL = window.MPHUB_RACING_LINE;
  const S = window.MphubSim;
  const $ = (id) => document.getElementById(id);
  const params = new URLSearchParams(location.search);
  const speedFactor = Math.max(0.1, Math.min(64, parseFloat(params.get('speed') || '1') || 1));
  // ?stepped=1 (tests): the simulation runs only the time granted by window.mphub.run(seconds),
  // at the usual pace per frame, so a scripted driver's reaction time does not depend on the
  // machine's frame rate.
  const stepped = params.get('stepped') === '1';
  let granted = 0;
  const waiting = [];     // resolvers of run() promises
  const G = 9.81;
  const DEG = 180 / Math.PI;
  const fixed = S.fixed;     // toFixed without negative zeros

  // ------------------------------------------------------------ cross-check (JS vs CasADi)
  function scaledError(a, ref) {
    let e = 0;
    for (let i = 0; i < ref.length; i++) {
      const d = Math.abs(a[i] - ref[i]) / Math.max(1, Math.abs(ref[i]));
      if (!(d <= e)) e = d;              // NaN counts as a failure
    }
    return e;
  }
  function runCrosscheck() {
    const C = window.MPHUB_CROSSCHECK, t0 = performance.now();
    const pc = Float64Array.from(D.car_params), pb = Float64Array.from(D.bridge_params);
    let x = Float64Array.from(C.car_step.x0), carErr = 0;
    for (let k = 0; k < C.car_step.U.length; k++) {
      x = P.car_step(x, C.car_step.U[k], pc).x_next;
      carErr = Math.max(carErr, scaledError(x, C.car_step.X[k]));
    }
    const cc = C.coupled_step;
    let xc = Float64Array.from(cc.x0), z = new Float64Array(D.n_bridge_states), cErr = 0, zErr = 0, zMax = 0;
    for (let k = 0; k < cc.U.length; k++) {
      const o = P.coupled_step(xc, cc.U[k], cc.s[k], z, pc, pb);
      xc = o.x_next; z = o.z_next;
      cErr = Math.max(cErr, scaledError(xc, cc.X[k]));
      for (let i = 0; i < z.length; i++) { zErr = Math.max(zErr, Math.abs(z[i] - cc.Z[k][i])); zMax = Math.max(zMax, Math.abs(cc.Z[k][i])); }
    }
    const cd = C.car_diagnostics;
    let dErr = 0;
    for (let i = 0; i < cd.X.length; i++) {
      const o = P.car_diagnostics(cd.X[i], cd.U[i], pc);
      cd.names.forEach((n, j) => { dErr = Math.max(dErr, scaledError(o[n], cd.out[i][j])); });
    }
    const zRel = zMax > 0 ? zErr / zMax : zErr;
    const maxError = Math.max(carErr, cErr, dErr, zRel);
    return {pass: maxError <= C.tolerance && Number.isFinite(maxError), maxError, carStepError: carErr,
            coupledStepError: cErr, bridgeStateError: zRel, diagnosticsError: dErr,
            carSteps: C.car_step.U.length, coupledSteps: cc.U.length, tolerance: C.tolerance,
            ms: performance.now() - t0};
  }

  // ------------------------------------------------------------ simulation
  const sim = new S.Sim(P, D, RL, {stale: D.line_stale});
  // Served by `mphub demo --serve`: the server writes a per-run token into the page it serves, and
  // accepts a re-solve only with that token in a header (a page of another site cannot read it).
  const serveTokenTag = document.querySelector('meta[name="mphub-token"]');
  const serveToken = serveTokenTag ? serveTokenTag.getAttribute('content') : null;
  const serverMode = !!serveToken && (location.protocol === 'http:' || location.protocol === 'https:');

  // ------------------------------------------------------------ canvases and the cached track layer
  const view = $('view'), ctx = view.getContext('2d');
  let W = 0, H = 0;
  // The right column keeps its size when the window is tall enough and scales down to fit its
  // height otherwise; the caption and the controls stay left of it.
  const side = $('side');
  function layout() {
    side.style.setProperty('--side-scale', '1');
    const natural = side.offsetHeight, fit = Math.min(1, (H - 20) / Math.max(natural, 1));
    side.style.setProperty('--side-scale', fit.toFixed(4));
    document.body.style.setProperty('--side-width', Math.ceil(side.offsetWidth * fit + 20) + 'px');
  }
  function resize() { W = view.width = window.innerWidth; H = view.height = window.innerHeight; layout(); }
  window.addEventListener('resize', resize); resize();
  if (typeof ResizeObserver === 'function') new ResizeObserver(layout).observe(side);

  let layer = null;      // {canvas, lineCanvas, x0, y1, scale}
  function bbox(track, margin) {
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    const c = track.centre;
    for (let i = 0; i < c.n; i++) {
      x0 = Math.min(x0, c.x[i]); x1 = Math.max(x1, c.x[i]); y0 = Math.min(y0, c.y[i]); y1 = Math.max(y1, c.y[i]);
    }
    return {x0: x0 - margin, x1: x1 + margin, y0: y0 - margin, y1: y1 + margin};
  }
  function edgePath(g, track, side, extra, toPx, i0, i1) {
    const n = track.centre.n;
    for (let k = i0; k <= i1; k++) {
      const i = ((k % n) + n) % n;
      const [ex, ey] = track.edge(i, side, extra);
      const [px, py] = toPx(ex, ey);
      if (k === i0) g.moveTo(px, py); else g.lineTo(px, py);
    }
  }
  function polyPath(g, pts, toPx) {      // a closed sub-path through [x, y] points (m)
    pts.forEach((q, k) => { const [px, py] = toPx(q[0], q[1]); if (k) g.lineTo(px, py); else g.moveTo(px, py); });
    g.closePath();
  }
  function ribbon(g, track, extraL, extraR, toPx, i0, i1) {
    // Quads between the left and right offsets of segments i0..i1 (one path, nonzero fill).
    const n = track.centre.n;
    for (let k = i0; k < i1; k++) {
      const i = ((k % n) + n) % n, j = (i + 1) % n;
      const a = toPx(...track.edge(i, 1, extraL)), b = toPx(...track.edge(j, 1, extraL));
      const c = toPx(...track.edge(j, -1, extraR)), d = toPx(...track.edge(i, -1, extraR));
      g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.lineTo(c[0], c[1]); g.lineTo(d[0], d[1]); g.closePath();
    }
  }
  function viaductRange(track) {
    const v = track.viaduct; if (!v) return null;
    const a = track.centre.locate(v.s_start_m), b = track.centre.locate(v.s_start_m + v.n_spans * v.span_m);
    let i1 = b.i + 1; if (i1 < a.i) i1 += track.centre.n;
    return {i0: a.i, i1};
  }
  function buildLayer() {
    const track = sim.track, margin = 60;   // beyond it the page background is the same grass
    const bb = bbox(track, margin);
    let scale = 5;
    while ((bb.x1 - bb.x0) * (bb.y1 - bb.y0) * scale * scale > 2.4e7) scale *= 0.9;
    const cw = Math.ceil((bb.x1 - bb.x0) * scale), ch = Math.ceil((bb.y1 - bb.y0) * scale);
    const cv = document.createElement('canvas'); cv.width = cw; cv.height = ch;
    const g = cv.getContext('2d');
    const toPx = (x, y) => [(x - bb.x0) * scale, (bb.y1 - y) * scale];
    const n = track.centre.n;
    g.fillStyle = '#2c5426'; g.fillRect(0, 0, cw, ch);
    // outlines at the barriers, the edges and the edge lines (smoothed, without the loops an
    // offset curve makes inside tight corners)
    const barrierL = track.outline(1, D.barrier_offset_m), barrierR = track.outline(-1, D.barrier_offset_m);
    const edgeL = track.outline(1, 0), edgeR = track.outline(-1, 0);
    // run-off grass up to the barriers: the ring between the two barrier outlines
    g.beginPath(); polyPath(g, barrierL, toPx); polyPath(g, barrierR, toPx); g.fillStyle = '#4f8a3c'; g.fill('evenodd');
    // a lake under the viaduct (inside the layer, which ends 60 m beyond the centre line)
    const vr = viaductRange(track);
    if (vr) {
      const mid = track.centre.locate(track.viaduct.s_start_m + 0.5 * track.viaduct.n_spans * track.viaduct.span_m);
      const [px, py] = toPx(track.centre.x[mid.i], track.centre.y[mid.i]);
      const along = 0.42 * track.viaduct.n_spans * track.viaduct.span_m * scale, across = 48 * scale;
      g.fillStyle = '#2d6aa3';
      g.beginPath(); g.ellipse(px, py, along, across, -track.heading[mid.i], 0, 2 * Math.PI); g.fill();
    }
    // barriers
    g.lineJoin = 'round'; g.setLineDash([]);
    for (const outline of [barrierL, barrierR]) {
      g.beginPath(); polyPath(g, outline, toPx);
      g.strokeStyle = '#c8c8c8'; g.lineWidth = Math.max(2, 1.0 * scale); g.stroke();
      g.setLineDash([2 * scale, 2 * scale]); g.strokeStyle = '#d23'; g.lineWidth = Math.max(1, 0.5 * scale); g.stroke(); g.setLineDash([]);
    }
    // asphalt: the ring between the two edges
    g.beginPath(); polyPath(g, edgeL, toPx); polyPath(g, edgeR, toPx); g.fillStyle = '#55575c'; g.fill('evenodd');
    // kerbs on the corners: red/white stripes on both edges
    for (let i = 0; i < n; i++) {
      if (Math.abs(track.kappa[i]) < 1 / 160) continue;
      const j = (i + 1) % n;
      g.fillStyle = (i % 2) ? '#e33' : '#f4f4f4';
      for (const side of [1, -1]) {
        const a = toPx(...track.edge(i, side, 0)), b = toPx(...track.edge(j, side, 0));
        const c = toPx(...track.edge(j, side, -1.0)), d = toPx(...track.edge(i, side, -1.0));
        g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.lineTo(c[0], c[1]); g.lineTo(d[0], d[1]); g.closePath(); g.fill();
      }
    }
    // edge lines
    g.strokeStyle = '#eee'; g.lineWidth = Math.max(1, 0.25 * scale);
    for (const side of [1, -1]) { g.beginPath(); polyPath(g, track.outline(side, -0.3), toPx); g.stroke(); }
    // viaduct: concrete deck, railings, piers at the supports
    if (vr) {
      g.beginPath(); ribbon(g, track, 1.2, 1.2, toPx, vr.i0, vr.i1); g.fillStyle = '#8d8f93'; g.fill();
      g.strokeStyle = '#222'; g.lineWidth = Math.max(2, 0.6 * scale);
      for (const side of [1, -1]) { g.beginPath(); edgePath(g, track, side, 1.2, toPx, vr.i0, vr.i1); g.stroke(); }
      const v = track.viaduct;
      for (let k = 0; k <= v.n_spans; k++) {
        const loc = track.centre.locate(v.s_start_m + k * v.span_m), i = loc.i;
        const cx = track.centre.x[i], cy = track.centre.y[i];
        g.fillStyle = '#2b2b2b';
        for (const side of [1, -1]) {
          const w = (side > 0 ? track.wl[i] : track.wr[i]) + 2.6;
          const [px, py] = toPx(cx + side * w * track.nx[i], cy + side * w * track.ny[i]);
          g.beginPath(); g.arc(px, py, 1.4 * scale, 0, 2 * Math.PI); g.fill();
        }
        g.strokeStyle = '#333'; g.lineWidth = Math.max(1, 0.3 * scale);
        const a = toPx(...track.edge(i, 1, 1.2)), b = toPx(...track.edge(i, -1, 1.2));
        g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke();
      }
    }
    // start / finish
    {
      const a = track.edge(0, 1, 0), b = track.edge(0, -1, 0), cells = 8;
      for (let k = 0; k < cells; k++) for (let r = 0; r < 2; r++) {
        const f0 = k / cells, f1 = (k + 1) / cells, o = r * 1.2;
        const p = (f, off) => toPx(a[0] + f * (b[0] - a[0]) + off * track.centre.tx[0], a[1] + f * (b[1] - a[1]) + off * track.centre.ty[0]);
        const q = [p(f0, o), p(f1, o), p(f1, o + 1.2), p(f0, o + 1.2)];
        g.fillStyle = ((k + r) % 2) ? '#111' : '#fff';
        g.beginPath(); g.moveTo(...q[0]); g.lineTo(...q[1]); g.lineTo(...q[2]); g.lineTo(...q[3]); g.closePath(); g.fill();
      }
    }
    if (layer && layer.image) URL.revokeObjectURL(layer.image.src);
    layer = {canvas: cv, image: null, lineCanvas: null, x0: bb.x0, y1: bb.y1, scale, w: cw, h: ch, toPx};
    mountLayer();
    imageOfLayer(layer);
    buildMinimap(sim.track);
  }
  // The driven line (shown with T) on its own layer, drawn the first time it is needed.
  function buildLineLayer() {
    const {w: cw, h: ch, scale, toPx} = layer;
    const lc = document.createElement('canvas'); lc.width = cw; lc.height = ch;
    const lg = lc.getContext('2d'), L = sim.line.loop;
    let vmax = 1; for (let i = 0; i < L.n; i++) vmax = Math.max(vmax, Math.hypot(sim.line.vx_mps[i], sim.line.vy_mps[i]));
    lg.lineWidth = Math.max(2, 0.6 * scale);
    for (let i = 0; i < L.n; i++) {
      const j = (i + 1) % L.n, v = Math.hypot(sim.line.vx_mps[i], sim.line.vy_mps[i]) / vmax;
      lg.strokeStyle = `hsl(${Math.round(240 * v)}, 90%, 55%)`;
      const a = toPx(L.x[i], L.y[i]), b = toPx(L.x[j], L.y[j]);
      lg.beginPath(); lg.moveTo(a[0], a[1]); lg.lineTo(b[0], b[1]); lg.stroke();
    }
    layer.lineCanvas = lc;
    mountLayer();
  }

  // ------------------------------------------------------------ minimap
  const mini = $('minimap'), mctx = mini.getContext('2d');
  let miniCache = null, miniTf = null;
  function fitTransform(track, w, h, pad) {
    const bb = bbox(track, 0);
    const s = Math.min((w - 2 * pad) / (bb.x1 - bb.x0), (h - 2 * pad) / (bb.y1 - bb.y0));
    const ox = (w - s * (bb.x1 - bb.x0)) / 2, oy = (h - s * (bb.y1 - bb.y0)) / 2;
    return {s, toPx: (x, y) => [ox + (x - bb.x0) * s, oy + (bb.y1 - y) * s],
            toWorld: (px, py) => [bb.x0 + (px - ox) / s, bb.y1 - (py - oy) / s]};
  }
  function buildMinimap(track) {
    miniCache = document.createElement('canvas'); miniCache.width = mini.width; miniCache.height = mini.height;
    const g = miniCache.getContext('2d');
    miniTf = fitTransform(track, mini.width, mini.height, 10);
    g.strokeStyle = '#bbb'; g.lineWidth = 4; g.lineJoin = 'round';
    g.beginPath();
    for (let i = 0; i <= track.centre.n; i++) { const k = i % track.centre.n; const [x, y] = miniTf.toPx(track.centre.x[k], track.centre.y[k]); if (i) g.lineTo(x, y); else g.moveTo(x, y); }
    g.stroke();
    const vr = viaductRange(track);
    if (vr) {
      g.strokeStyle = '#4ad'; g.lineWidth = 6; g.beginPath();
      for (let k = vr.i0; k <= vr.i1; k++) { const i = k % track.centre.n; const [x, y] = miniTf.toPx(track.centre.x[i], track.centre.y[i]); if (k === vr.i0) g.moveTo(x, y); else g.lineTo(x, y); }
      g.stroke();
    }
  }
  function drawMinimap() {
    mctx.clearRect(0, 0, mini.width, mini.height);
    mctx.drawImage(miniCache, 0, 0);
    if (editor.active) return;
    const [x, y] = miniTf.toPx(sim.x[0], sim.x[1]);
    mctx.fillStyle = '#f33'; mctx.beginPath(); mctx.arc(x, y, 4, 0, 2 * Math.PI); mctx.fill();
  }

  // ------------------------------------------------------------ main view
  // The cached track layer is a DOM canvas moved with a CSS transform (the compositor scrolls it,
  // nothing is redrawn); the car, always at the centre of the window, has its own small canvas.
  let showVectors = false;
  const world = $('world'), carCv = $('car'), cctx = carCv.getContext('2d');
  function mountLayer() {
    const base = layer.image || layer.canvas;
    if (layer.lineCanvas) world.replaceChildren(base, layer.lineCanvas); else world.replaceChildren(base);
  }
  // A static <img> of the layer costs the compositor less per frame than a huge canvas element.
  function imageOfLayer(L) {
    L.canvas.toBlob((blob) => {
      if (!blob || layer !== L) return;
      const img = new Image();
      img.onload = () => { if (layer === L) { L.image = img; mountLayer(); } };
      img.src = URL.createObjectURL(blob);
    });
  }
  function drawView() {
    const L = layer, s = L.scale;
    const cx = (sim.x[0] - L.x0) * s, cy = (L.y1 - sim.x[1]) * s;
    const sx = Math.round(cx - W / 2), sy = Math.round(cy - H / 2);
    world.style.transform = `translate(${-sx}px, ${-sy}px)`;
    if (showVectors && !L.lineCanvas) buildLineLayer();
    if (L.lineCanvas) L.lineCanvas.style.display = showVectors ? '' : 'none';
    const cw = carCv.width;
    carCv.style.transform = `translate(${W / 2 - cw / 2 + (cx - sx - W / 2)}px, ${H / 2 - cw / 2 + (cy - sy - H / 2)}px)`;
    cctx.clearRect(0, 0, cw, cw);
    drawCar(cctx, cw / 2, cw / 2, s);
  }
  function drawCar(ctx, px, py, s) {
    const psi = sim.x[2], len = D.car_length_m * s, wid = D.car_width_m * s;
    ctx.save(); ctx.translate(px, py); ctx.rotate(-psi);
    const wl = 0.7 * s, ww = 0.3 * s;
    const wheels = [[D.car_length_m * 0.3, D.car_width_m * 0.42, true], [D.car_length_m * 0.3, -D.car_width_m * 0.42, true],
                    [-D.car_length_m * 0.3, D.car_width_m * 0.42, false], [-D.car_length_m * 0.3, -D.car_width_m * 0.42, false]];
    ctx.fillStyle = '#111';
    for (const [wx, wy, front] of wheels) {
      ctx.save(); ctx.translate(wx * s, -wy * s); if (front) ctx.rotate(-sim.u[0]);
      ctx.fillRect(-wl, -ww, 2 * wl, 2 * ww); ctx.restore();
    }
    ctx.fillStyle = sim.mode === 'auto' ? '#e23' : '#f80';
    ctx.fillRect(-len / 2, -wid / 2 * 0.8, len, wid * 0.8);
    ctx.fillStyle = '#222'; ctx.fillRect(len * 0.05, -wid * 0.3, len * 0.18, wid * 0.6);
    ctx.fillStyle = '#fff'; ctx.fillRect(len * 0.38, -wid * 0.35, len * 0.08, wid * 0.7);
    if (sim.u[2] > 0 || sim.u[1] < 0) { ctx.fillStyle = '#f22'; ctx.fillRect(-len / 2 - 2, -wid * 0.35, 3, wid * 0.7); }
    if (showVectors) {
      const d = sim.diag, k = s / 1000;        // 1 m per kN
      ctx.lineWidth = 2;
      wheels.forEach(([wx, wy, front], i) => {
        let fx = d.Fx[i], fy = d.Fy[i];
        if (front) { const c = Math.cos(sim.u[0]), sn = Math.sin(sim.u[0]); const a = fx * c - fy * sn; fy = fx * sn + fy * c; fx = a; }
        arrow(ctx, wx * s, -wy * s, wx * s + fx * k, -wy * s - fy * k, '#ff0');
      });
      arrow(ctx, 0, 0, sim.x[3] * 0.3 * s, -sim.x[4] * 0.3 * s, '#0ff');
    }
    ctx.restore();
  }
  function arrow(ctx, x0, y0, x1, y1, col) {
    ctx.strokeStyle = col; ctx.fillStyle = col;
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
    const a = Math.atan2(y1 - y0, x1 - x0);
    ctx.beginPath(); ctx.moveTo(x1, y1); ctx.lineTo(x1 - 6 * Math.cos(a - 0.4), y1 - 6 * Math.sin(a - 0.4));
    ctx.lineTo(x1 - 6 * Math.cos(a + 0.4), y1 - 6 * Math.sin(a + 0.4)); ctx.closePath(); ctx.fill();
  }

  // ------------------------------------------------------------ g-g panel
  const gg = $('gg'), gctx = gg.getContext('2d'), trail = [];
  function drawGG() {
    const w = gg.width, h = gg.height, c = w / 2, rg = (w / 2 - 10) / 2.5;  // 2.5 g at the edge
    gctx.clearRect(0, 0, w, h);
    gctx.strokeStyle = '#556'; gctx.lineWidth = 1;
    for (const r of [1, 2]) { gctx.beginPath(); gctx.arc(c, c, r * rg, 0, 2 * Math.PI); gctx.stroke(); }
    gctx.beginPath(); gctx.moveTo(c, 4); gctx.lineTo(c, h - 4); gctx.moveTo(4, c); gctx.lineTo(w - 4, c); gctx.stroke();
    gctx.fillStyle = '#889'; gctx.fillText('1 g', c + rg + 2, c - 2); gctx.fillText('2 g', c + 2 * rg + 2, c - 2);
    const ax = sim.diag.ax[0] / G, ay = sim.diag.ay[0] / G;
    trail.push([ay, ax]); if (trail.length > 90) trail.shift();
    gctx.fillStyle = 'rgba(120, 200, 255, 0.35)';
    for (const [a, b] of trail) gctx.fillRect(c - a * rg - 1, c - b * rg - 1, 2, 2);
    gctx.fillStyle = '#ff4'; gctx.beginPath(); gctx.arc(c - ay * rg, c - ax * rg, 4, 0, 2 * Math.PI); gctx.fill();
  }

  // ------------------------------------------------------------ bridge panel
  const br = $('bridge'), bctx = br.getContext('2d');
  let wPeak = 0;
  function drawBridge() {
    const w = br.width, h = br.height, n = D.n_spans, pad = 8, spanPx = (w - 2 * pad) / n, base = 40;
    const resp = P.bridge_response(sim.z, sim.pb), np = D.n_points;
    const Mref = (D.weight_N) * D.span_m / 4;
    let wmax = 0; for (let i = 0; i < resp.w.length; i++) wmax = Math.max(wmax, Math.abs(resp.w[i]));
    wPeak = Math.max(wPeak * 0.995, wmax, D.weight_N * D.static_midspan_per_N);
    const depth = 36, k = depth / wPeak;   // px per m: the peak deflection is drawn `depth` px deep
    bctx.clearRect(0, 0, w, h);
    bctx.fillStyle = '#2d6aa3'; bctx.fillRect(0, base + 50, w, h - base - 50);
    for (let sp = 0; sp < n; sp++) {
      const xa = pad + sp * spanPx;
      bctx.fillStyle = '#444'; bctx.fillRect(xa - 3, base + 4, 6, h - base);
      bctx.lineWidth = 5;
      for (let i = 0; i < np - 1; i++) {
        const m = resp.M[sp * np + i] / Mref;
        const col = m >= 0 ? `rgb(${Math.round(120 + 135 * Math.min(1, m))},${Math.round(120 - 80 * Math.min(1, m))},90)`
                           : `rgb(90,${Math.round(120 + 60 * Math.min(1, -m))},${Math.round(120 + 135 * Math.min(1, -m))})`;
        bctx.strokeStyle = col;
        bctx.beginPath();
        bctx.moveTo(xa + spanPx * i / (np - 1), base + k * resp.w[sp * np + i]);
        bctx.lineTo(xa + spanPx * (i + 1) / (np - 1), base + k * resp.w[sp * np + i + 1]);
        bctx.stroke();
      }
    }
    bctx.fillStyle = '#444'; bctx.fillRect(w - pad - 3, base + 4, 6, h - base);
    if (sim.onBridge) {   // the load: a marker above the deck, below the scale label
      const xl = pad + sim.sBridge / D.span_m * spanPx;
      bctx.fillStyle = '#ff4'; bctx.beginPath(); bctx.moveTo(xl, base - 6); bctx.lineTo(xl - 5, base - 16); bctx.lineTo(xl + 5, base - 16); bctx.fill();
    }
    // the drawing's scale: a bar `depth` px long and the deflection it stands for
    bctx.fillStyle = '#ccc'; bctx.font = '10px sans-serif';
    bctx.fillRect(w - pad - 2, 2, 2, depth * 0.25);
    bctx.textAlign = 'right';
    bctx.fillText(`deflection scale: ${fixed(depth * 0.25, 0)} px = ${fixed(1000 * wPeak * 0.25, 3)} mm`, w - pad - 6, 10);
    bctx.textAlign = 'left';
  }

  // ------------------------------------------------------------ aero flow panel (flow.js)
  // 30 solver steps a second (the panel's default is 60) keeps its share of the frame near 1.5 ms
  // so the page holds 60 fps on a 2-core machine; update/draw still run every frame.
  const FLOW_OPTIONS = {stepsPerSecond: 30, budgetMs: 4.0, vMaxMps: D.v_max_mps};
  let flowPanel = null;
  if (window.MphubFlow && typeof window.MphubFlow.createPanel === 'function') {
    try { flowPanel = window.MphubFlow.createPanel($('flow'), FLOW_OPTIONS); } catch (e) { console.warn('flow panel:', e.message); flowPanel = null; }
  }
  if (flowPanel) {
    flowPanel.drawScale($('flow-scale'));
    $('flow-scale-lo').textContent = '0';
    $('flow-scale-mid').textContent = `air speed / car speed`;
    $('flow-scale-hi').textContent = fixed(flowPanel.scaleMax(), 1);
  } else $('flow-text').textContent = 'flow panel not available';
  function drawAero(dtFrame) {
    // in the car's frame the air comes from the front, or from behind when reversing
    const v = sim.speed(), reversing = sim.x[3] < 0;
    const beta = Math.atan2(sim.x[4], Math.max(Math.abs(sim.x[3]), 0.5)) * (reversing ? -1 : 1);
    if (flowPanel) { flowPanel.update(v, beta, dtFrame); flowPanel.draw(reversing); }
  }

  // ------------------------------------------------------------ numbers on the page
  // Every number shown in a frame comes from one read of the simulation's state (readouts), and
  // the captions quote the very strings of the panels beside them.
  function fmtLap(t) {
    if (t === null || t === undefined || !isFinite(t)) return '–';
    const m = Math.floor(t / 60), sec = (t - 60 * m).toFixed(3);
    return m ? `${m} min ${sec.padStart(6, '0')} s` : `${sec} s`;
  }
  function readouts() {
    const d = sim.diag, v = sim.speed(), rpm = sim.rpm(), beta = sim.sideSlip();
    const grip = Math.max(...d.grip), tarmacOrGrass = sim.onTrack ? 'on track' : `grass μ ${fixed(D.grass_mu, 2)}`;
    const bridge = P.bridge_midspan(sim.z, sim.pb).w_mid;
    const dafPeak = sim.crossing ? sim.crossing.peak : (sim.dafPeaks.length ? sim.dafPeak : null);
    const span = sim.onBridge ? Math.min(D.n_spans - 1, Math.floor(sim.sBridge / D.span_m)) : -1;
    const pedalThr = sim.mode === 'auto' ? Math.max(0, sim.u[1] * Math.sign(sim.x[3] || 1)) : sim.input.throttle;
    const pedalBrk = sim.mode === 'auto' ? Math.max(0, -sim.u[1] * Math.sign(sim.x[3] || 1)) : sim.input.brake;
    const engineBraking = sim.mode !== 'auto' && !sim.input.throttle && !sim.input.brake && sim.u[1] < 0;
    return {
      speed: fixed(3.6 * v, 0), gear: sim.gear < 0 ? 'R' : String(sim.gear), rpm: fixed(rpm, 0), rpmShare: rpm / S.GEARBOX.rpmLimit,
      pedalThr, pedalBrk: engineBraking ? -sim.u[1] : Math.max(pedalBrk, sim.u[2]), engineBraking,
      steer: fixed(sim.u[0] * DEG, 1) + '°',
      assistDeg: fixed((sim.u[0] - sim.steerDriver) * DEG, 1) + '°',
      assist: sim.mode === 'auto' ? 'auto' : (sim.assist ? `on ${fixed((sim.u[0] - sim.steerDriver) * DEG, 1)}°` : 'off'),
      yaw: fixed(sim.x[5] * DEG, 1) + '°/s', beta: fixed(beta * DEG, 1) + '°',
      af: fixed(0.5 * (d.alpha[0] + d.alpha[1]) * DEG, 2) + '°', ar: fixed(0.5 * (d.alpha[2] + d.alpha[3]) * DEG, 2) + '°',
      ax: fixed(d.ax[0] / G, 2) + ' g', ay: fixed(d.ay[0] / G, 2) + ' g',
      // the handbrake's locked wheels slide a little past the friction circle (see docs/demo.md)
      grip: fixed(100 * Math.min(1, grip), 0) + ' %', surface: sim.onBridge ? 'viaduct' : tarmacOrGrass,
      loads: d.Fz.map((f, i) => f / D.static_wheel_loads_N[i]),
      loadPct: d.Fz.map((f, i) => fixed(100 * f / D.static_wheel_loads_N[i], 0)),
      drag: fixed(Math.abs(d.drag[0]), 0), down: fixed(d.downforce[0], 0),
      thrShare: fixed(100 * Math.max(0, sim.u[1]), 0),
      f1: fixed(D.f1_hz, 2), span, ratio: fixed(sim.daf, 2), dafPeak: dafPeak === null ? '–' : fixed(dafPeak, 2),
      wMidMm: fixed(1000 * Math.max(...Array.from(bridge, Math.abs)), 3),
      raw: {ax: d.ax[0], ay: d.ay[0], v, thr: sim.u[1], assistDeg: (sim.u[0] - sim.steerDriver) * DEG},
    };
  }

  // ------------------------------------------------------------ HUD
  function setText(id, text) { const el = $(id); if (el.textContent !== text) el.textContent = text; }
  function setBar(id, f) { $(id).style.width = (100 * Math.max(0, Math.min(1, f))).toFixed(1) + '%'; }
  function lapNote() {
    const lim = sim.lapLimits.length ? sim.lapLimits[sim.lapLimits.length - 1] : null;
    const step = sim.line.stepM;
    let text = sim.optimalLap ? `optimiser: the lap-time problem on its ${fixed(step, 2)} m grid, car centre ` +
      `${fixed(D.edge_margin_m, 1)} m inside the edges, tyres within peak slip.` : '';
    if (lim && sim.optimalLap) {
      text += ` Last lap: up to ${fixed(Math.max(0, lim.beyondMarginM), 2)} m past that margin, ` +
        `slip up to ${fixed(Math.max(0, lim.slipOverRad) * DEG, 1)}° past the peak.`;
    }
    return text;
  }
  function drawHud(r) {
    setText('hud-speed', r.speed);
    setText('hud-gear', r.gear);
    $('gear-box').classList.toggle('refused', sim.gearLimited);
    setText('gear-cue', sim.gearCue);
    setText('hud-rpm', r.rpm); setBar('bar-rpm', r.rpmShare);
    $('bar-rpm').style.background = r.rpmShare > S.GEARBOX.rpmAutoUp / S.GEARBOX.rpmLimit ? '#e44' : '#6cf';
    setBar('bar-thr', r.pedalThr); setBar('bar-brk', r.pedalBrk);
    $('bar-brk').className = r.engineBraking ? 'eb' : 'r';
    setText('hud-steer', r.steer); setText('hud-assist', r.assist);
    setText('hud-yaw', r.yaw); setText('hud-beta', r.beta);
    setText('hud-af', r.af); setText('hud-ar', r.ar);
    setText('hud-ax', r.ax); setText('hud-ay', r.ay);
    setText('hud-grip', r.grip); setText('hud-surface', r.surface);
    for (let i = 0; i < 4; i++) {
      const f = r.loads[i], el = $('load-' + i);
      el.style.height = Math.min(100, 50 * f).toFixed(0) + '%';
      const red = Math.max(0, Math.min(1, (f - 1) / 0.8));
      el.style.background = `rgb(${Math.round(80 + 175 * red)},${Math.round(200 - 140 * red)},70)`;
      setText('load-t' + i, ['FL', 'FR', 'RL', 'RR'][i] + ' ' + r.loadPct[i]);
    }
    setText('aero-drag', r.drag); setText('aero-down', r.down);
    setText('bridge-title', sim.track.viaduct ? `viaduct: ${D.n_spans} × ${fixed(D.span_m, 0)} m spans, coloured by bending moment`
      : 'viaduct: none on this track (too short for it)');
    setText('bridge-text', `f1 = ${r.f1} Hz · ` + (r.span >= 0
      ? `load on span ${r.span + 1}, its mid-span deflection ${r.ratio} × static`
      : 'load off the viaduct') + ` · DAF ${sim.crossing ? 'this crossing' : 'last crossing'} ${r.dafPeak} · mid-span w max ${r.wMidMm} mm`);
    setText('mode', sim.mode === 'auto' ? 'SELF-DRIVING' : 'YOU DRIVE');
    setText('speedx', speedFactor !== 1 ? '× ' + speedFactor : '');
    setText('lap-cur', sim.lapStart === null ? 'out lap' : fmtLap(sim.t - sim.lapStart));
    setText('lap-last', fmtLap(sim.lapTimes.length ? sim.lapTimes[sim.lapTimes.length - 1] : null));
    setText('lap-best', fmtLap(sim.lapTimes.length ? Math.min(...sim.lapTimes) : null));
    setText('lap-opt', fmtLap(sim.optimalLap));
    setText('lap-n', String(sim.lap));
    setText('lap-note', lapNote());
    const st = $('stale');
    st.hidden = !sim.lineStale;
    setText('stale', sim.lineStale ? 'Racing line out of date: following the centre line' + (serverMode ? ' (edit → save & re-solve)' : ' (run mphub demo --serve to re-solve)') : '');
    setText('perf', `${fixed(perf.fps, 0)} fps · physics ${fixed(perf.physicsMs, 2)} ms/frame · JS vs CasADi ${crosscheck.pass ? 'OK' : 'FAIL'} (${crosscheck.maxError.toExponential(1)})`);
    setText('caption', caption(r));
  }

  // A caption explains what the car does now, quoting the numbers of the panels. Its topic is
  // the first (in this order) whose condition holds; a topic already shown stays while a
  // looser condition holds (hysteresis instead of holding old numbers).
  const TOPICS = [
    {name: 'viaduct', on: (r) => sim.onBridge, stay: (r) => sim.onBridge,
     text: (r) => `Viaduct: the car's weight plus ${r.down} N of downforce is a moving load on span ${r.span + 1}; each ${fixed(D.span_m, 0)} m span rings at f1 = ${r.f1} Hz; the peak mid-span deflection of this crossing is ${r.dafPeak} × the static one (DAF).`},
    {name: 'grass', on: (r) => !sim.onTrack, stay: (r) => !sim.onTrack,
     text: (r) => `Grass: peak friction drops from μ ${fixed(D.tarmac_mu, 2)} to ${fixed(D.grass_mu, 2)}; the same generated physics runs with another parameter vector.`},
    {name: 'assist', on: (r) => sim.mode !== 'auto' && sim.assist && Math.abs(r.raw.assistDeg) > 1.0,
     stay: (r) => sim.mode !== 'auto' && sim.assist && Math.abs(r.raw.assistDeg) > 0.3,
     text: (r) => `Driver assist: the hands counter-steer (steer ${r.steer}, of it assist ${r.assistDeg}) against a yaw rate of ${r.yaw} and a side-slip of ${r.beta}; H turns it off.`},
    {name: 'braking', on: (r) => r.raw.ax < -6 && r.raw.thr < 0, stay: (r) => r.raw.ax < -4 && r.raw.thr < 0,
     text: (r) => `Braking on the rear tyres only: a_x ${r.ax}; the load moves forward (FL ${r.loadPct[0]} %, FR ${r.loadPct[1]} %, RL ${r.loadPct[2]} %, RR ${r.loadPct[3]} % of static) and the rear friction ellipse sets the limit.`},
    {name: 'cornering', on: (r) => Math.abs(r.raw.ay) > 9, stay: (r) => Math.abs(r.raw.ay) > 7,
     text: (r) => `Cornering: a_y ${r.ay}; lateral load transfer loads the outer wheels; the load-sensitive Magic-Formula rear tyres slip ${r.ar}.`},
    {name: 'aero', on: (r) => r.raw.v > 45, stay: (r) => r.raw.v > 42,
     text: (r) => `Aero: downforce ${r.down} N and drag ${r.drag} N grow with v²; downforce adds grip at speed.`},
    {name: 'accelerating', on: (r) => r.raw.ax > 3 && r.raw.thr > 0, stay: (r) => r.raw.ax > 2 && r.raw.thr > 0,
     text: (r) => `Accelerating: a_x ${r.ax}, the throttle asks for ${r.thrShare} % of the rear tyres' friction-ellipse headroom left by the cornering force.`},
    {name: 'self-driving', on: (r) => sim.mode === 'auto' && !sim.lineStale, stay: (r) => false,
     text: (r) => 'Self-driving the optimiser\'s racing line (press any drive key to take over, ? for help).'},
  ];
  let topic = null;
  function caption(r) {
    const t = TOPICS.find((c) => (c === topic ? c.stay(r) || c.on(r) : c.on(r))) || null;
    topic = t;
    return t ? t.text(r) : '';
  }

  // ------------------------------------------------------------ input
  const keys = new Set();
  const DRIVE_KEYS = new Set(['ArrowLeft', 'ArrowRight', 'ArrowUp', 'ArrowDown', 'KeyA', 'KeyD', 'KeyW', 'KeyS', 'Space', 'KeyC', 'KeyV', 'KeyE']);
  function takeOver() {
    if (sim.mode !== 'auto') return;
    sim.mode = 'manual';
    const limit = sim.steerLimit(sim.speed());
    sim.steerDriver = Math.max(-limit, Math.min(limit, sim.u[0])); sim.steer = sim.u[0];
  }
  const help = $('help');
  function toggleHelp(show) { help.hidden = show === undefined ? !help.hidden : !show; }
  function updateDriverInput() {
    const left = keys.has('ArrowLeft') || keys.has('KeyA'), right = keys.has('ArrowRight') || keys.has('KeyD');
    sim.input.steer = (left ? 1 : 0) - (right ? 1 : 0);
    sim.input.throttle = (keys.has('ArrowUp') || keys.has('KeyW')) ? 1 : 0;
    sim.input.brake = (keys.has('ArrowDown') || keys.has('KeyS')) ? 1 : 0;
    sim.input.hb = keys.has('Space') ? 1 : 0;
  }
  window.addEventListener('keydown', (ev) => {
    if (editor.active) { if (ev.code === 'Escape') editor.cancel(); return; }
    if (ev.key === '?') { toggleHelp(); ev.preventDefault(); return; }
    if (ev.code === 'Escape') { toggleHelp(false); return; }
    if (DRIVE_KEYS.has(ev.code)) { takeOver(); ev.preventDefault(); }
    if (ev.repeat) { keys.add(ev.code); updateDriverInput(); return; }
    keys.add(ev.code);
    switch (ev.code) {
      case 'KeyC': sim.shift(+1); break;
      case 'KeyV': sim.shift(-1); break;
      case 'KeyE': sim.reverse(); break;
      case 'KeyT': showVectors = !showVectors; break;
      case 'KeyH': sim.assist = !sim.assist; break;
      case 'KeyR': sim.reset(sim.mode); trail.length = 0; break;
      case 'Enter': sim.reset('auto'); break;
      case 'KeyK': editor.open(); break;
    }
    updateDriverInput();
  });
  window.addEventListener('keyup', (ev) => { keys.delete(ev.code); updateDriverInput(); });
  window.addEventListener('blur', () => { keys.clear(); updateDriverInput(); });
  $('btn-auto').addEventListener('click', () => sim.reset('auto'));
  $('btn-edit').addEventListener('click', () => editor.open());
  $('btn-help').addEventListener('click', () => toggleHelp());

  // ------------------------------------------------------------ track editor
  const editor = {
    active: false, pts: [], drag: -1, tf: null, original: null,
    open() {
      this.active = true; this.original = this.specOf(sim.track);
      const c = sim.track.centre, step = Math.max(1, Math.round(c.n / 36));
      this.pts = [];
      for (let i = 0; i < c.n; i += step) this.pts.push([c.x[i], c.y[i], sim.track.wr[i], sim.track.wl[i]]);
      this.tf = fitTransform(sim.track, W - side.offsetWidth * Number(side.style.getPropertyValue('--side-scale') || 1) - 40, H - 60, 40);
      $('editor').hidden = false; $('ed-solve').hidden = !serverMode; $('ed-status').textContent = '';
      view.hidden = false; document.body.classList.add('editing');
      this.rebuild();
    },
    specOf(track) {
      return {name: track.name, x_m: Array.from(track.centre.x), y_m: Array.from(track.centre.y),
              w_tr_right_m: Array.from(track.wr), w_tr_left_m: Array.from(track.wl)};
    },
    // Periodic Catmull-Rom spline through the control points, resampled about every 3 m.
    spline() {
      const p = this.pts, n = p.length, out = {x_m: [], y_m: [], w_tr_right_m: [], w_tr_left_m: []};
      for (let i = 0; i < n; i++) {
        const a = p[(i - 1 + n) % n], b = p[i], c = p[(i + 1) % n], d = p[(i + 2) % n];
        const m = Math.max(1, Math.round(Math.hypot(c[0] - b[0], c[1] - b[1]) / 3));
        for (let k = 0; k < m; k++) {
          const t = k / m, t2 = t * t, t3 = t2 * t;
          const f = (q) => 0.5 * (2 * b[q] + (-a[q] + c[q]) * t + (2 * a[q] - 5 * b[q] + 4 * c[q] - d[q]) * t2 + (-a[q] + 3 * b[q] - 3 * c[q] + d[q]) * t3);
          out.x_m.push(f(0)); out.y_m.push(f(1));
          out.w_tr_right_m.push(b[2] + t * (c[2] - b[2])); out.w_tr_left_m.push(b[3] + t * (c[3] - b[3]));
        }
      }
      out.name = 'edited';
      return out;
    },
    rebuild() {
      const spec = this.spline();
      try { this.track = new S.Track(spec, sim.track.viaduct); this.error = ''; } catch (e) { this.error = e.message; }
      this.spec = spec; this.draw();
      if (this.track) { buildMinimap(this.track); drawMinimap(); }
    },
    draw() {
      const tf = this.tf;
      ctx.fillStyle = '#1d3a1a'; ctx.fillRect(0, 0, W, H);
      const t = this.track;
      if (t) {
        ctx.lineJoin = 'round';
        ctx.beginPath(); ribbon(ctx, t, 0, 0, tf.toPx, 0, t.centre.n); ctx.fillStyle = '#666'; ctx.fill();
        const vr = viaductRange(t);
        if (vr) { ctx.beginPath(); ribbon(ctx, t, 0, 0, tf.toPx, vr.i0, vr.i1); ctx.fillStyle = '#4ad'; ctx.fill(); }
      }
      ctx.strokeStyle = 'rgba(255,255,255,0.4)'; ctx.lineWidth = 1;
      ctx.beginPath(); this.pts.forEach((q, i) => { const [x, y] = tf.toPx(q[0], q[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); }); ctx.closePath(); ctx.stroke();
      this.pts.forEach((q, i) => {
        const [x, y] = tf.toPx(q[0], q[1]);
        ctx.fillStyle = i === this.drag ? '#ff4' : (i === 0 ? '#f44' : '#fff');
        ctx.beginPath(); ctx.arc(x, y, 6, 0, 2 * Math.PI); ctx.fill();
      });
      $('ed-status').textContent = this.error ? 'invalid: ' + this.error : `${this.pts.length} points, ${t ? t.length.toFixed(0) : '?'} m`;
    },
    pick(px, py) {
      let best = -1, bd = 144;
      this.pts.forEach((q, i) => { const [x, y] = this.tf.toPx(q[0], q[1]); const d = (x - px) ** 2 + (y - py) ** 2; if (d < bd) { bd = d; best = i; } });
      return best;
    },
    movePoint(i, x, y) { this.pts[i][0] = x; this.pts[i][1] = y; this.rebuild(); },
    addPoint(x, y) {
      let best = 0, bd = Infinity; const n = this.pts.length;
      for (let i = 0; i < n; i++) {
        const a = this.pts[i], b = this.pts[(i + 1) % n];
        const d = Math.hypot(x - (a[0] + b[0]) / 2, y - (a[1] + b[1]) / 2);
        if (d < bd) { bd = d; best = i; }
      }
      const a = this.pts[best];
      this.pts.splice(best + 1, 0, [x, y, a[2], a[3]]); this.rebuild();
    },
    deletePoint(i) { if (this.pts.length > 4) { this.pts.splice(i, 1); this.rebuild(); } },
    csv() { return this.track ? this.track.toCSV() : sim.track.toCSV(); },
    done() {
      if (!this.track || this.error) return;
      sim.setTrack(this.spec, sim.track.viaduct, true); sim.reset('auto');
      this.close();
    },
    cancel() { this.close(); },
    close() { this.active = false; $('editor').hidden = true; view.hidden = true; document.body.classList.remove('editing'); buildLayer(); },
    exportCSV() {
      const blob = new Blob([this.csv()], {type: 'text/csv'});
      const a = document.createElement('a'); a.href = URL.createObjectURL(blob); a.download = 'track.csv';
      document.body.appendChild(a); a.click(); a.remove();
    },
    async solve() {
      $('ed-status').textContent = 'solving the lap on the server…';
      try {
        const res = await fetch('/solve', {method: 'POST', headers: {'Content-Type': 'text/csv', 'X-Mphub-Token': serveToken}, body: this.csv()});
        if (!res.ok) throw new Error(await res.text());
        const line = await res.json();
        this.close(); sim.setRacingLine(line); buildLayer();
      } catch (e) { $('ed-status').textContent = 'solve failed: ' + e.message; }
    },
  };
  view.addEventListener('mousedown', (ev) => {
    if (!editor.active) return;
    const i = editor.pick(ev.offsetX, ev.offsetY);
    if (ev.button === 2 || (ev.shiftKey && i >= 0)) { if (i >= 0) editor.deletePoint(i); return; }
    editor.drag = i; editor.draw();
  });
  view.addEventListener('mousemove', (ev) => {
    if (!editor.active || editor.drag < 0) return;
    const [x, y] = editor.tf.toWorld(ev.offsetX, ev.offsetY); editor.movePoint(editor.drag, x, y);
  });
  window.addEventListener('mouseup', () => { if (editor.active && editor.drag >= 0) { editor.drag = -1; editor.draw(); } });
  view.addEventListener('dblclick', (ev) => { if (editor.active) { const [x, y] = editor.tf.toWorld(ev.offsetX, ev.offsetY); editor.addPoint(x, y); } });
  view.addEventListener('contextmenu', (ev) => { if (editor.active) ev.preventDefault(); });
  $('ed-done').addEventListener('click', () => editor.done());
  $('ed-cancel').addEventListener('click', () => editor.cancel());
  $('ed-export').addEventListener('click', () => editor.exportCSV());
  $('ed-solve').addEventListener('click', () => editor.solve());

  // ------------------------------------------------------------ frame loop
  const perf = {fps: 0, physicsMs: 0, frames: 0, since: performance.now(), frameTimes: []};
  let last = null, hudAt = 0;
  const prof = {view: 0, small: 0, aero: 0, hud: 0, n: 0};
  function frame(ts) {
    if (last === null) last = ts;
    const dtFrame = Math.min(0.1, (ts - last) / 1000); last = ts;
    if (!editor.active) {
      const t0 = performance.now();
      let dtSim = dtFrame * speedFactor;
      if (stepped) { dtSim = Math.min(dtSim, granted); granted -= dtSim; }
      sim.advance(dtSim, Math.ceil(0.1 * speedFactor / sim.dt));
      sim.refreshDiag();
      const ms = performance.now() - t0;
      perf.physicsMs = perf.physicsMs ? 0.95 * perf.physicsMs + 0.05 * ms : ms;
      const t1 = performance.now(); drawView(); const t2 = performance.now(); drawMinimap(); drawGG(); const t3 = performance.now();
      drawAero(dtFrame); const t4 = performance.now();
      drawHud(readouts());                       // every number of the frame from one state
      if (ts - hudAt > 95) { drawBridge(); hudAt = ts; }
      if (stepped && granted <= 0 && waiting.length) { const st = window.mphub.state(); waiting.splice(0).forEach((done) => done(st)); }
      const t5 = performance.now();
      prof.view += t2 - t1; prof.small += t3 - t2; prof.aero += t4 - t3; prof.hud += t5 - t4; prof.n++;
    }
    perf.frames++;
    perf.frameTimes.push(ts); while (perf.frameTimes.length && ts - perf.frameTimes[0] > 1000) perf.frameTimes.shift();
    perf.fps = perf.frameTimes.length > 1 ? 1000 * (perf.frameTimes.length - 1) / (ts - perf.frameTimes[0]) : 0;
    requestAnimationFrame(frame);
  }

  const crosscheck = runCrosscheck();
  buildLayer();
  drawHud(readouts()); drawBridge();
  requestAnimationFrame(frame);

  window.mphub = {
    sim, crosscheck, editor, speedFactor, prof,
    // ?stepped=1: grant `seconds` of simulated time; resolves with the state once they have run
    run(seconds) { granted += seconds; return new Promise((done) => waiting.push(done)); },
    flowStats: () => (flowPanel ? flowPanel.stats() : null),
    state() {
      return {t: sim.t, x: sim.x[0], y: sim.x[1], psi: sim.x[2], vx: sim.x[3], vy: sim.x[4], r: sim.x[5],
              u: Array.from(sim.u), lap: sim.lap, lapTimes: sim.lapTimes.slice(), lapsOnTrack: sim.lapsOnTrack.slice(),
              lapLimits: sim.lapLimits.map((l) => Object.assign({}, l)), lapRunning: sim.lapStart !== null,
              beta: sim.sideSlip(), assist: sim.assist, gearLimited: sim.gearLimited, gearCue: sim.gearCue, gearRefusals: sim.gearRefusals,
              airFrom: sim.x[3] < 0 ? 'behind' : 'front',
              steerDriver: sim.steerDriver, steerLimit: sim.steerLimit(sim.speed()), rpmPeak: sim.rpmPeak,
              input: Object.assign({}, sim.input), help: !help.hidden, caption: $('caption').textContent,
              pending: granted,
              optimalLap: sim.optimalLap, auto: sim.mode === 'auto', onTrack: sim.onTrack, onBridge: sim.onBridge,
              daf: sim.daf, dafPeak: sim.dafPeak, dafPeaks: sim.dafPeaks.slice(), gear: sim.gear, rpm: sim.rpm(),
              fps: perf.fps, physicsMsPerFrame: perf.physicsMs, lineStale: sim.lineStale, steps: sim.steps,
              trackLength: sim.track.length, showVectors, editing: editor.active, events: sim.events.length};
    },
  };
})();
