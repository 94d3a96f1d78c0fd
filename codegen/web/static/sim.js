// mphub demo: the simulation core (no DOM). Classic script: defines globalThis.MphubSim, so the
// page can load it from file:// and node can load it with require().
//
// The physics is NOT here: every physical relation is a generated function of physics.js
// (coupled_step, car_diagnostics, viaduct_outputs). This file only holds the game layer: track
// geometry lookups, the driver-input layer (steering, driver assist, pedals, gearbox, engine
// braking), the tracking controller that drives the racing line, lap timing and the bridge's
// dynamic amplification factor bookkeeping. Whatever this layer does, it only chooses the input
// u = [delta, thr, hb] of the generated step; the step itself is never altered.
(function () {
  'use strict';

  const TWO_PI = 2 * Math.PI;
  function wrapAngle(a) { return a - TWO_PI * Math.round(a / TWO_PI); }
  function clamp(v, lo, hi) { return v < lo ? lo : (v > hi ? hi : v); }
  // v.toFixed(digits) without the negative zero ("-0.00" for -0.001 is "0.00").
  function fixed(v, digits) { const t = v.toFixed(digits); return /^-0\.?0*$/.test(t) ? t.slice(1) : t; }
  // Linear interpolation in a table (xs increasing), held constant beyond its ends.
  function interp(xs, ys, x) {
    const n = xs.length;
    if (!(x > xs[0])) return ys[0];
    if (x >= xs[n - 1]) return ys[n - 1];
    let lo = 0, hi = n - 1;
    while (hi - lo > 1) { const m = (lo + hi) >> 1; if (xs[m] <= x) lo = m; else hi = m; }
    return ys[lo] + (x - xs[lo]) / (xs[hi] - xs[lo]) * (ys[hi] - ys[lo]);
  }

  // Where a reset puts the car: behind the start line when it is straight there (|curvature|
  // below kappaStraight from clearBehindM before to clearAheadM after the car), else on the
  // straightest stretch.
  // onLineM: a car placed at most this far past the line starts its timed lap at the reset;
  // lapShare: the share of the lap a timed lap must cover to count; a step of the car's place on
  // the centre line longer than jumpM (m) is a jump of the projection (cutting across), not driving.
  const START = {behindLineM: 3.0, clearBehindM: 10.0, clearAheadM: 60.0, kappaStraight: 1 / 200, onLineM: 2.0,
                 lapShare: 0.9, jumpM: 25.0};

  // ---------------------------------------------------------------- closed polylines
  class Loop {
    // A closed polyline with cumulative arc length and a local nearest-point search.
    constructor(xs, ys) {
      const n = xs.length;
      if (n < 4) throw new Error('a closed loop needs at least 4 points, got ' + n);
      this.n = n;
      this.x = Float64Array.from(xs);
      this.y = Float64Array.from(ys);
      this.s = new Float64Array(n + 1);
      this.tx = new Float64Array(n);
      this.ty = new Float64Array(n);
      this.seg = new Float64Array(n);
      for (let i = 0; i < n; i++) {
        const j = (i + 1) % n;
        const dx = this.x[j] - this.x[i], dy = this.y[j] - this.y[i];
        const l = Math.hypot(dx, dy) || 1e-9;
        this.seg[i] = l; this.tx[i] = dx / l; this.ty[i] = dy / l;
        this.s[i + 1] = this.s[i] + l;
      }
      this.length = this.s[n];
    }
    // Nearest point: {i, f (0..1 along segment i), s, n (signed, left positive), d2}.
    project(px, py, hint, window) {
      const n = this.n;
      let best = null;
      const test = (i) => {
        const dx = px - this.x[i], dy = py - this.y[i];
        let t = dx * this.tx[i] + dy * this.ty[i];
        t = clamp(t, 0, this.seg[i]);
        const qx = this.x[i] + t * this.tx[i], qy = this.y[i] + t * this.ty[i];
        const d2 = (px - qx) * (px - qx) + (py - qy) * (py - qy);
        if (best === null || d2 < best.d2) {
          best = {i: i, f: t / this.seg[i], s: this.s[i] + t, d2: d2,
                  n: this.tx[i] * dy - this.ty[i] * dx};
        }
      };
      if (hint === undefined || hint === null || hint < 0) {
        for (let i = 0; i < n; i++) test(i);
      } else {
        const w = Math.min(window || 25, n);
        for (let k = -w; k <= w; k++) test(((hint + k) % n + n) % n);
        if (best.d2 > 400) { best = null; for (let i = 0; i < n; i++) test(i); }
      }
      return best;
    }
    // Linear interpolation of a per-point array at (i, f).
    lerp(arr, i, f) { const j = (i + 1) % this.n; return arr[i] + f * (arr[j] - arr[i]); }
    lerpAngle(arr, i, f) { const j = (i + 1) % this.n; return arr[i] + f * wrapAngle(arr[j] - arr[i]); }
    // Index and fraction at arc length s.
    locate(s) {
      s = ((s % this.length) + this.length) % this.length;
      let lo = 0, hi = this.n;
      while (hi - lo > 1) { const m = (lo + hi) >> 1; if (this.s[m] <= s) lo = m; else hi = m; }
      return {i: lo, f: (s - this.s[lo]) / this.seg[lo]};
    }
  }

  // ---------------------------------------------------------------- the track
  class Track {
    // Centre line, widths, edges, curvature and the viaduct's place on the centre line.
    constructor(spec, viaduct) {
      this.name = spec.name || 'track';
      this.centre = new Loop(spec.x_m, spec.y_m);
      const n = this.centre.n;
      this.wr = Float64Array.from(spec.w_tr_right_m);
      this.wl = Float64Array.from(spec.w_tr_left_m);
      if (this.wr.length !== n || this.wl.length !== n) throw new Error('track widths must match the centre line');
      this.nx = new Float64Array(n); this.ny = new Float64Array(n);
      this.kappa = new Float64Array(n); this.heading = new Float64Array(n);
      const c = this.centre;
      for (let i = 0; i < n; i++) {
        const h = (i - 1 + n) % n;
        let tx = c.tx[h] + c.tx[i], ty = c.ty[h] + c.ty[i];
        const l = Math.hypot(tx, ty) || 1; tx /= l; ty /= l;
        this.nx[i] = -ty; this.ny[i] = tx;
        this.heading[i] = Math.atan2(ty, tx);
        const dpsi = wrapAngle(Math.atan2(c.ty[i], c.tx[i]) - Math.atan2(c.ty[h], c.tx[h]));
        this.kappa[i] = dpsi / (0.5 * (c.seg[h] + c.seg[i]));
      }
      this.length = c.length;
      this.viaduct = viaduct || null;
      if (this.viaduct && this.viaduct.s_start_m + this.viaduct.n_spans * this.viaduct.span_m > this.length) {
        // an edited track got shorter than the viaduct's place on it: keep the viaduct on the lap
        this.viaduct = Object.assign({}, this.viaduct, {s_start_m: Math.max(0, this.length - this.viaduct.n_spans * this.viaduct.span_m) * 0.5});
      }
    }
    edge(i, side, extra) {  // side +1 left, -1 right
      const w = (side > 0 ? this.wl[i] : this.wr[i]) + (extra || 0);
      return [this.centre.x[i] + side * w * this.nx[i], this.centre.y[i] + side * w * this.ny[i]];
    }
    // Arc length (m) where the car is placed at a reset: a few metres behind the start line
    // when the track is straight there, else on the straightest stretch of the lap (a custom
    // track's first point may lie in a corner).
    startS() {
      const c = this.centre, n = c.n, L = this.length;
      const straight = (s0, len) => {       // largest |curvature| over [s0, s0 + len]
        let worst = 0;
        for (let s = s0; s <= s0 + len; s += 2) { const q = c.locate(s); worst = Math.max(worst, Math.abs(this.kappa[q.i])); }
        return worst;
      };
      const before = Math.min(START.behindLineM, 0.05 * L);
      if (straight(-before - START.clearBehindM, START.clearBehindM + before + START.clearAheadM) < START.kappaStraight) return L - before;
      let best = 0, bestWorst = Infinity;
      const len = Math.min(START.clearAheadM + START.clearBehindM, 0.25 * L);
      for (let i = 0; i < n; i += Math.max(1, Math.round(n / 400))) {
        const w = straight(c.s[i], len);
        if (w < bestWorst) { bestWorst = w; best = c.s[i]; }
      }
      return (best + START.clearBehindM) % L;
    }
    // The outline at a fixed distance `extra` beyond an edge (side +1 left, -1 right) as [x, y]
    // pairs, for drawing: offset points closer to another part of the centre line than their own
    // distance (the loop an offset curve makes inside a corner tighter than it) are dropped, and
    // the rest is rounded by corner cutting (Chaikin), so barriers and grass edges stay smooth.
    outline(side, extra, passes) {
      const c = this.centre, n = c.n, pts = [];
      for (let i = 0; i < n; i++) {
        const w = (side > 0 ? this.wl[i] : this.wr[i]) + extra;
        const [px, py] = this.edge(i, side, extra);
        if (this.distanceToCentre(px, py, i, 2 * w + 10) >= 0.97 * w) pts.push([px, py]);
      }
      let out = pts;
      for (let p = 0; p < (passes === undefined ? 3 : passes); p++) {
        const m = out.length, next = [];
        for (let k = 0; k < m; k++) {
          const a = out[k], b = out[(k + 1) % m];
          next.push([0.75 * a[0] + 0.25 * b[0], 0.75 * a[1] + 0.25 * b[1]], [0.25 * a[0] + 0.75 * b[0], 0.25 * a[1] + 0.75 * b[1]]);
        }
        out = next;
      }
      return out;
    }
    // Distance (m) from (px, py) to the centre line's segments within `reach` metres of point i.
    distanceToCentre(px, py, i, reach) {
      const c = this.centre, n = c.n;
      let best = Infinity;
      for (const dir of [1, -1]) {
        let along = 0;
        for (let k = 0; k < n && along <= reach; k++) {
          const j = ((i + dir * k) % n + n) % n, seg = dir > 0 ? j : (j - 1 + n) % n;
          const dx = px - c.x[seg], dy = py - c.y[seg];
          const t = clamp(dx * c.tx[seg] + dy * c.ty[seg], 0, c.seg[seg]);
          best = Math.min(best, Math.hypot(dx - t * c.tx[seg], dy - t * c.ty[seg]));
          along += c.seg[seg];
        }
      }
      return best;
    }
    // Arc length from the viaduct's start, wrapped to [-L/2, L/2).
    viaductPosition(s) {
      if (!this.viaduct) return -1e4;
      let d = s - this.viaduct.s_start_m;
      d = ((d + 0.5 * this.length) % this.length + this.length) % this.length - 0.5 * this.length;
      return d;
    }
    toCSV() {
      const c = this.centre;
      let out = '# x_m,y_m,w_tr_right_m,w_tr_left_m\n';
      for (let i = 0; i < c.n; i++) {
        out += [c.x[i], c.y[i], this.wr[i], this.wl[i]].map((v) => fixed(v, 3)).join(',') + '\n';
      }
      return out;
    }
  }

  // ---------------------------------------------------------------- the racing line
  class RacingLine {
    // The optimiser's line (positions, heading, speeds, controls) as a closed loop.
    constructor(line) {
      this.loop = new Loop(line.x_m, line.y_m);
      const need = ['psi_rad', 'vx_mps', 'vy_mps', 'r_radps', 'delta_rad', 'F_drive_N', 'F_brake_N', 't_s', 'kappa_radpm'];
      for (const k of need) {
        if (!line[k] || line[k].length !== this.loop.n) throw new Error('racing line field ' + k + ' is missing or has the wrong length');
        this[k] = Float64Array.from(line[k]);
      }
      this.Fx = new Float64Array(this.loop.n);
      for (let i = 0; i < this.loop.n; i++) this.Fx[i] = this.F_drive_N[i] - this.F_brake_N[i];
      // the front tyres' slip on the line (racing_line.json /2 carries it per wheel; 0 for older lines)
      const af = line.alpha_FL_rad, ar = line.alpha_FR_rad;
      this.frontSlip = new Float64Array(this.loop.n);
      if (af && ar && af.length === this.loop.n) {
        for (let i = 0; i < this.loop.n; i++) this.frontSlip[i] = Math.max(Math.abs(af[i]), Math.abs(ar[i]));
      }
      // the optimiser's grid step (m): its nodes are equally spaced in s
      this.stepM = line.s_m && line.s_m.length > 1 ? (line.s_m[line.s_m.length - 1] - line.s_m[0]) / (line.s_m.length - 1) : null;
    }
    sample(i, f) {
      const L = this.loop;
      return {psi: L.lerpAngle(this.psi_rad, i, f), vx: L.lerp(this.vx_mps, i, f), vy: L.lerp(this.vy_mps, i, f),
              r: L.lerp(this.r_radps, i, f), delta: L.lerp(this.delta_rad, i, f), Fx: L.lerp(this.Fx, i, f),
              kappa: L.lerp(this.kappa_radpm, i, f), frontSlip: L.lerp(this.frontSlip, i, f)};
    }
  }

  // A drivable stand-in when the racing line is out of date: the centre line with a cautious
  // speed profile (a driver's rule of thumb, not the car's physics).
  function centreLineFallback(track, wheelbase, aLat, aLong, vMax) {
    const c = track.centre, n = c.n;
    const v = new Float64Array(n);
    for (let i = 0; i < n; i++) v[i] = Math.min(vMax, Math.sqrt(aLat / Math.max(Math.abs(track.kappa[i]), 1e-6)));
    for (let pass = 0; pass < 2; pass++) {
      for (let k = 0; k < 2 * n; k++) { const i = k % n, j = (i + 1) % n; v[j] = Math.min(v[j], Math.sqrt(v[i] * v[i] + 2 * aLong * c.seg[i])); }
      for (let k = 2 * n; k > 0; k--) { const i = k % n, h = (i - 1 + n) % n; v[h] = Math.min(v[h], Math.sqrt(v[i] * v[i] + 2 * aLong * c.seg[h])); }
    }
    const t = new Float64Array(n), z = new Float64Array(n), r = new Float64Array(n), d = new Float64Array(n);
    for (let i = 1; i < n; i++) t[i] = t[i - 1] + 2 * c.seg[i - 1] / (v[i - 1] + v[i]);
    for (let i = 0; i < n; i++) { r[i] = v[i] * track.kappa[i]; d[i] = wheelbase * track.kappa[i]; }
    return new RacingLine({x_m: c.x, y_m: c.y, psi_rad: track.heading, vx_mps: v, vy_mps: z, r_radps: r,
                           delta_rad: d, F_drive_N: z, F_brake_N: z, t_s: t, kappa_radpm: track.kappa});
  }

  // ---------------------------------------------------------------- gearbox (driver-input layer)
  // Six forward gears and reverse; a gear scales the throttle by the engine's torque share at its
  // rpm (full above 3,500 rpm, the clutch slips in first and reverse) and the rev limiter fades it
  // out over the last 150 rpm below 8,000 rpm (so the rpm settles below the limit instead of
  // overshooting it). Top speeds per gear at the limiter, m/s; sixth exceeds the optimiser's v_max
  // so auto mode never caps the optimal profile. A downshift that would put the engine above the
  // limiter is refused. Off the throttle in a forward gear the engine brakes: thr = -engineBrake
  // times the rpm's share of the range from idle to the limiter (a share of the rear tyres'
  // friction-ellipse headroom, like every thr).
  const GEARBOX = {vTop: [25, 38, 52, 66, 80, 95], vTopReverse: 18, rpmIdle: 1000, rpmFullTorque: 3500,
                   rpmLimit: 8000, rpmLimiterBand: 150, rpmAutoUp: 7600, minShare: 0.35, engineBrake: 0.15,
                   reverseBelowMps: 1.0, cueS: 0.8};
  function gearTop(gear) { return gear < 0 ? GEARBOX.vTopReverse : GEARBOX.vTop[gear - 1]; }
  function engineRpm(gear, speed) {
    const rpm = GEARBOX.rpmLimit * Math.abs(speed) / gearTop(gear);
    if (gear === 1 || gear === -1) return Math.max(GEARBOX.rpmFullTorque, rpm);
    return Math.max(GEARBOX.rpmIdle, rpm);
  }
  function throttleScale(gear, speed) {
    const rpm = engineRpm(gear, speed), g = GEARBOX;
    if (rpm >= g.rpmLimit) return 0;
    const torque = clamp(g.minShare + (1 - g.minShare) * (rpm - g.rpmIdle) / (g.rpmFullTorque - g.rpmIdle), g.minShare, 1);
    return torque * clamp((g.rpmLimit - rpm) / g.rpmLimiterBand, 0, 1);
  }
  function engineBraking(gear, speed) {   // thr (<= 0) off the throttle
    if (gear < 1) return 0;
    const g = GEARBOX, rpm = engineRpm(gear, speed);
    return -g.engineBrake * clamp((rpm - g.rpmIdle) / (g.rpmLimit - g.rpmIdle), 0, 1);
  }
  function autoGear(speed) {
    for (let g = 1; g <= 6; g++) if (Math.abs(speed) < GEARBOX.vTop[g - 1] * GEARBOX.rpmAutoUp / GEARBOX.rpmLimit) return g;
    return 6;
  }

  // ---------------------------------------------------------------- steering (driver-input layer)
  // A key asks for full lock or nothing; hands turn the wheel at a finite rate and never ask for
  // more than the tyres can use. The steer limit at speed v is the car's own (data.js
  // steer_limit, from codegen.web.steer_limit_table: the steady-cornering steer at which the
  // front tyres reach their peak slip angle at the grip limit, with a margin). The wheel turns
  // to the limit in lockTimeS and back to the centre in returnTimeS, so its rate falls with
  // speed as the limit does.
  const STEERING = {lockTimeS: 0.35, returnTimeS: 0.2};
  // The driver assist: the hands' counter-steer. It adds to the driver's steer a feedback on
  // the yaw rate's excess over the yaw rate that steer asks for (v delta / L, at most the grip
  // limit a_lat / v) and on the side-slip beyond betaFree (rad); above vMinMps only, never beyond
  // delta_max. It changes only u[0]: the physics step is the same with the assist on or off.
  // The self-driving speed margin where the line's front slip exceeds `from` of the tyre's peak slip
  // angle: the speed asked for falls by up to `cut` (3.5 %) at the peak. Measured: without it
  // tum-racecar runs wide in Berlin's hairpin (97.9 s against the optimiser's 85.96 s); with it
  // 86.38 s (docs/demo.md).
  const SLIP_MARGIN = {from: 0.9, cut: 0.035};
  const ASSIST = {kYaw: 0.12, kBeta: 1.0, betaFree: 0.02, vMinMps: 4.0};

  // ---------------------------------------------------------------- the simulation
  class Sim {
    constructor(physics, data, lineJson, options) {
      options = options || {};
      this.P = physics;
      this.data = data;
      this.dt = data.dt;
      const par = (name) => data.car_params[data.param_names.indexOf(name)];
      this.pCar = Float64Array.from(data.car_params);
      this.pGrass = Float64Array.from(data.grass_params);
      this.pb = Float64Array.from(data.bridge_params);
      this.nz = data.n_bridge_states;
      this.mass = par('m');
      this.wheelbase = par('a') + par('b');
      this.deltaMax = par('delta_max');
      this.steerTable = data.steer_limit;
      this.peakSlip = data.peak_slip_rad;            // [front, rear] of the Magic Formula
      this.edgeMargin = data.edge_margin_m;          // the optimiser keeps the car's centre this far inside
      this.assist = options.assist === undefined ? true : !!options.assist;
      this.lineJson = lineJson;
      this.setTrack(lineJson.track, lineJson.viaduct, options.stale === true);
      this.speedMargin = options.speedMargin || 1.0;
      this.log = null;
      this.reset('auto');
    }

    setTrack(trackSpec, viaduct, stale) {
      this.track = new Track(trackSpec, viaduct === undefined ? this.lineJson.viaduct : viaduct);
      this.lineStale = !!stale;
      this.line = this.lineStale
        ? centreLineFallback(this.track, this.wheelbase, 7.0, 5.0, 60.0)
        : new RacingLine(this.lineJson.line);
      this.optimalLap = this.lineStale ? null : this.lineJson.lap_time_s;
      this.startS = this.track.startS();
    }

    setRacingLine(lineJson) {  // a freshly solved line for the current (edited) track
      this.lineJson = lineJson;
      this.setTrack(lineJson.track, lineJson.viaduct, false);
      this.reset(this.mode);
    }

    reset(mode) {
      this.mode = mode || this.mode || 'auto';
      const L = this.line, tr = this.track;
      // the start: the line's point nearest the track's start position
      const q = tr.centre.locate(this.startS);
      const px = tr.centre.x[q.i] + q.f * tr.centre.seg[q.i] * tr.centre.tx[q.i];
      const py = tr.centre.y[q.i] + q.f * tr.centre.seg[q.i] * tr.centre.ty[q.i];
      const on = L.loop.project(px, py, -1), ref = L.sample(on.i, on.f);
      this.x = new Float64Array(6);
      this.x[0] = L.loop.x[on.i] + on.f * L.loop.seg[on.i] * L.loop.tx[on.i];
      this.x[1] = L.loop.y[on.i] + on.f * L.loop.seg[on.i] * L.loop.ty[on.i];
      this.x[2] = ref.psi;
      if (this.mode === 'auto') { this.x[3] = ref.vx; this.x[4] = ref.vy; this.x[5] = ref.r; }
      this.u = new Float64Array(3);
      this.z = new Float64Array(this.nz);
      this.t = 0; this.steps = 0; this.acc = 0;
      this.input = {steer: 0, throttle: 0, brake: 0, hb: 0};
      this.gear = this.mode === 'auto' ? autoGear(this.x[3]) : 1;
      this.gearLimited = false; this.gearCue = ''; this.gearCueUntil = -1; this.gearRefusals = 0;
      this.lineHint = on.i; this.trackHint = -1;
      this.proj = tr.centre.project(this.x[0], this.x[1], -1);
      this.trackHint = this.proj.i;
      this.prevS = this.proj.s;
      // lap timing: a timed lap runs from one forward crossing of the start line to the next,
      // and counts when the car covered most of the lap in between (lapDist, signed)
      this.lap = 0; this.lapTimes = []; this.lapsOnTrack = []; this.lapLimits = [];
      this.lapStart = null; this.lapDist = 0;
      if (this.proj.s < START.onLineM) { this.lapStart = 0; this.lapDist = this.proj.s; }
      this.resetLapLimits();
      this.onTrack = true; this.onBridge = false; this.sBridge = -1e4;
      this.daf = 0; this.dafPeak = 0; this.dafPeaks = []; this.crossing = null;
      this.wMid = new Float64Array(this.data.n_spans);
      this.diag = this.P.car_diagnostics(this.x, this.u, this.pCar);
      this.steer = 0; this.steerDriver = 0; this.rpmPeak = this.rpm();
      this.events = [];
    }

    resetLapLimits() {
      // how far the timed lap went beyond the optimiser's limits (item: what the lap numbers mean)
      this.lapOffSteps = 0; this.lapBeyondMargin = 0; this.lapSlipOver = 0;
    }

    speed() { return Math.hypot(this.x[3], this.x[4]); }
    sideSlip() { return Math.atan2(this.x[4], this.x[3]); }
    steerLimit(v) { return Math.min(this.deltaMax, interp(this.steerTable.v_mps, this.steerTable.delta_rad, v)); }
    lateralLimit(v) { return interp(this.steerTable.v_mps, this.steerTable.a_lat_mps2, v); }

    // The hands on the wheel: the key's full-lock request, rate-limited, within the speed's limit.
    driverSteer() {
      const v = this.speed(), limit = this.steerLimit(v), target = this.input.steer * limit;
      const towardsCentre = Math.abs(target) < Math.abs(this.steerDriver) || target * this.steerDriver < 0;
      const rate = limit / (towardsCentre ? STEERING.returnTimeS : STEERING.lockTimeS) * this.dt;
      this.steerDriver = clamp(this.steerDriver + clamp(target - this.steerDriver, -rate, rate), -limit, limit);
      return this.steerDriver;
    }

    // The driver assist's counter-steer added to the driver's steer (see ASSIST).
    assistSteer(delta) {
      const vx = this.x[3], r = this.x[5], v = this.speed();
      if (vx < ASSIST.vMinMps) return delta;
      const rMax = this.lateralLimit(v) / v;
      const rRef = clamp(v * delta / this.wheelbase, -rMax, rMax);
      const beta = Math.atan2(this.x[4], vx);
      const betaOver = Math.sign(beta) * Math.max(0, Math.abs(beta) - ASSIST.betaFree);
      return clamp(delta - ASSIST.kYaw * (r - rRef) + ASSIST.kBeta * betaOver, -this.deltaMax, this.deltaMax);
    }

    // Driver-input layer: steering (and the assist), pedals, gearbox -> u = [delta, thr, hb].
    manualInput() {
      const inp = this.input, vx = this.x[3];
      const delta = this.driverSteer();
      this.steer = this.assist ? this.assistSteer(delta) : delta;
      let thr = 0;
      if (inp.brake > 0) {
        thr = Math.abs(vx) > 0.5 ? -inp.brake * Math.sign(vx) : clamp(-2 * vx, -1, 1) * inp.brake;
      } else if (inp.throttle > 0) {
        thr = (this.gear < 0 ? -1 : 1) * inp.throttle * throttleScale(this.gear, vx);
      } else if (vx > 1) {
        thr = engineBraking(this.gear, vx);
      }
      this.u[0] = this.steer; this.u[1] = clamp(thr, -1, 1); this.u[2] = inp.hb;
    }

    // Tracking controller: feed-forward from the line's steer and drive/brake force, feedback on
    // heading, yaw rate, lateral offset and speed.
    autoInput() {
      const x = this.x, L = this.line;
      const pr = L.loop.project(x[0], x[1], this.lineHint, 25);
      this.lineHint = pr.i;
      const look = L.loop.locate(pr.s + Math.max(this.speed(), 5) * 0.02);
      const ref = L.sample(look.i, look.f);
      const e = pr.n;                                 // car left of the line: positive
      const epsi = wrapAngle(x[2] - ref.psi);
      const v = this.speed();
      let delta = ref.delta - 1.0 * epsi - 0.12 * (x[5] - ref.r) - Math.atan(0.9 * e / Math.max(v, 8)) - 0.02 * e;
      delta = clamp(delta, -this.deltaMax, this.deltaMax);
      // where the line runs the front tyres near their peak slip angle the tracking has no lateral
      // force left to correct with: aim a little slower there (SLIP_MARGIN)
      const q = ref.frontSlip / this.data.peak_slip_rad[0];
      const near = clamp((q - SLIP_MARGIN.from) / (1 - SLIP_MARGIN.from), 0, 1);
      const vRef = Math.hypot(ref.vx, ref.vy) * this.speedMargin * (1 - SLIP_MARGIN.cut * near);
      const Fx = ref.Fx * this.speedMargin * this.speedMargin + this.mass * 3.0 * (vRef - v);
      this.u[0] = delta; this.u[2] = 0;
      // the pedal's share: the force asked over what a full pedal gives at this state (the one
      // actuator layer's pedal_capacity: the powertrain's or brakes' force within the tyres)
      const d = this.P.car_diagnostics(x, this.u, this.pGrassIf());
      const H = Fx >= 0 ? d.pedal_capacity[0] : d.pedal_capacity[1];
      let thr = H > 1 ? Fx / H : Math.sign(Fx);
      thr = clamp(thr, -1, 1);
      this.gear = autoGear(x[3]);
      if (thr > 0) thr *= throttleScale(this.gear, x[3]);
      this.u[1] = thr;
      this.steer = this.steerDriver = delta;
    }

    // Diagnostics (loads, forces, slip, accelerations, aero) at the current state and input.
    refreshDiag() { this.diag = this.P.car_diagnostics(this.x, this.u, this.pGrassIf()); return this.diag; }

    pGrassIf() { return this.onTrack ? this.pCar : this.pGrass; }

    step() {
      if (this.mode === 'auto') this.autoInput(); else this.manualInput();
      const p = this.pGrassIf();
      const x0 = this.log ? Array.from(this.x) : null;
      const o = this.P.coupled_step(this.x, this.u, this.sBridge, this.z, p, this.pb);
      this.x = o.x_next; this.z = o.z_next;
      if (this.log) this.record(x0, p);
      this.t += this.dt; this.steps++;
      this.afterStep();
      this.noteSlip(this.refreshDiag());
    }

    // Step log for tests: state, input, the driver's own steer and the next state of each step.
    startLog(maxSteps) { this.log = []; this.logMax = maxSteps || 5000; }
    stopLog() { const l = this.log; this.log = null; return l || []; }
    record(x0, p) {
      if (this.log.length >= this.logMax) return;
      this.log.push({t: this.t, x: x0, u: Array.from(this.u), steerKey: this.input.steer, steerDriver: this.steerDriver, assist: this.assist,
                     tarmac: p === this.pCar, sBridge: this.sBridge, xNext: Array.from(this.x)});
    }

    afterStep() {
      const tr = this.track;
      this.proj = tr.centre.project(this.x[0], this.x[1], this.trackHint, 25);
      const pr = this.proj;
      this.trackHint = pr.i;
      const wl = tr.centre.lerp(tr.wl, pr.i, pr.f), wr = tr.centre.lerp(tr.wr, pr.i, pr.f);
      this.onTrack = pr.n <= wl + 0.5 && -pr.n <= wr + 0.5;        // kerbs (0.5 m) count as track
      if (!this.onTrack) this.lapOffSteps++;
      this.lapBeyondMargin = Math.max(this.lapBeyondMargin, pr.n - (wl - this.edgeMargin), -pr.n - (wr - this.edgeMargin));
      const barrier = this.data.barrier_offset_m;
      if (pr.n > wl + barrier || -pr.n > wr + barrier) this.hitBarrier(pr, wl, wr, barrier);
      this.sBridge = tr.viaductPosition(pr.s);
      const span = this.data.span_m, nSpans = this.data.n_spans;
      this.onBridge = this.sBridge >= 0 && this.sBridge <= span * nSpans;
      if (this.onBridge || this.crossing) this.trackDaf(span, nSpans);
      this.rpmPeak = Math.max(this.rpmPeak, this.rpm());
      if (this.gearCueUntil >= 0 && this.t > this.gearCueUntil) { this.gearLimited = false; this.gearCue = ''; this.gearCueUntil = -1; }
      this.lapTiming(pr.s);
    }

    // The slip of the tyres beyond the Magic Formula's peak (rad), for the lap's record.
    noteSlip(diag) {
      const a = diag.alpha;
      const over = Math.max(Math.abs(a[0]) - this.peakSlip[0], Math.abs(a[1]) - this.peakSlip[0],
                            Math.abs(a[2]) - this.peakSlip[1], Math.abs(a[3]) - this.peakSlip[1]);
      this.lapSlipOver = Math.max(this.lapSlipOver, over);
    }

    hitBarrier(pr, wl, wr, barrier) {
      // The car stops against the barrier (a game rule): put it back inside, kill the speed.
      const tr = this.track, i = pr.i;
      const side = pr.n > 0 ? 1 : -1, w = (side > 0 ? wl : wr) + barrier - 0.5;
      const cx = tr.centre.x[i] + pr.f * tr.centre.seg[i] * tr.centre.tx[i];
      const cy = tr.centre.y[i] + pr.f * tr.centre.seg[i] * tr.centre.ty[i];
      this.x[0] = cx + side * w * tr.nx[i]; this.x[1] = cy + side * w * tr.ny[i];
      this.x[3] *= 0.2; this.x[4] = 0; this.x[5] = 0;
      this.events.push({t: this.t, type: 'barrier'});
    }

    // The DAF of the span under the car: the generated viaduct_outputs (its mid-span deflection
    // over the static one under the car's weight plus downforce); the rest is the crossing's record.
    trackDaf(span, nSpans) {
      const o = this.P.viaduct_outputs(this.x, this.sBridge, this.z, this.pGrassIf(), this.pb);
      this.wMid = o.w_mid;
      const k = Math.floor(this.sBridge / span);
      if (this.onBridge && k >= 0 && k < nSpans) {
        this.daf = o.daf[0];
        if (!this.crossing) this.crossing = {peak: 0, left: null};
        this.crossing.peak = Math.max(this.crossing.peak, this.daf);
        this.crossing.left = null;
      } else if (this.crossing) {
        if (this.crossing.left === null) this.crossing.left = this.t;
        this.daf = 0;
        if (this.t - this.crossing.left > 0.5) {
          this.dafPeak = this.crossing.peak; this.dafPeaks.push(this.crossing.peak); this.crossing = null;
        }
      }
    }

    // A lap counts when the car crosses the start line forwards having covered at least
    // START.lapShare of the lap since the timed lap began; every forward crossing starts a timed lap.
    lapTiming(s) {
      const Ltot = this.track.length;
      let ds = s - this.prevS;
      ds -= Ltot * Math.round(ds / Ltot);                // wrapped step along the centre line
      if (Math.abs(ds) > START.jumpM) ds = 0;            // the projection jumped (a cut): not driven
      this.lapDist += ds;
      const forwards = this.prevS > 0.5 * Ltot && s < 0.5 * Ltot && ds > 0;
      this.prevS = s;
      if (!forwards) return;
      const tCross = this.t - this.dt * s / Math.max(ds, 1e-9);   // when the car was on the line
      if (this.lapStart !== null && this.lapDist >= START.lapShare * Ltot) {
        this.lapTimes.push(tCross - this.lapStart);
        this.lapsOnTrack.push(this.lapOffSteps === 0);
        this.lapLimits.push({beyondMarginM: this.lapBeyondMargin, slipOverRad: this.lapSlipOver});
        this.lap++;
      }
      this.lapStart = tCross; this.lapDist = s; this.resetLapLimits();
    }

    // Run the fixed 250 Hz steps that fit in simSeconds (accumulator); returns the step count.
    advance(simSeconds, maxSteps, everyStep) {
      this.acc += simSeconds;
      let n = 0;
      const cap = maxSteps || 1e9;
      while (this.acc >= this.dt && n < cap) { this.step(); if (everyStep) everyStep(); this.acc -= this.dt; n++; }
      if (n >= cap) this.acc = 0;
      return n;
    }

    rpm() { return engineRpm(this.gear, this.x[3]); }

    cue(text) { this.gearLimited = true; this.gearCue = text; this.gearCueUntil = this.t + GEARBOX.cueS; this.gearRefusals++; }

    shift(d) {
      if (this.gear < 0) {
        if (d > 0 && Math.abs(this.x[3]) < GEARBOX.reverseBelowMps) this.gear = 1;
        else if (d > 0) this.cue('stop to leave reverse');
        return;
      }
      const g = clamp(this.gear + d, 1, 6);
      if (g < this.gear && engineRpm(g, this.x[3]) > GEARBOX.rpmLimit) {
        this.cue(`downshift refused: ${Math.round(engineRpm(g, this.x[3]))} rpm in ${g}`);
        return;
      }
      this.gear = g; this.gearLimited = false; this.gearCue = ''; this.gearCueUntil = -1;
    }

    reverse() {
      if (Math.abs(this.x[3]) < GEARBOX.reverseBelowMps) this.gear = this.gear < 0 ? 1 : -1;
      else this.cue('stop to select reverse');
    }
  }

  const api = {Sim, Track, RacingLine, Loop, GEARBOX, STEERING, ASSIST, START, engineRpm, throttleScale, engineBraking, autoGear,
               wrapAngle, centreLineFallback, fixed, interp};
  globalThis.MphubSim = api;
  if (typeof module !== 'undefined' && module.exports) module.exports = api;
})();
