/*
 * mphub-sym aero flow panel: 2D incompressible flow around the car (qualitative picture).
 *
 * JavaScript twin of mphub_sym/flow_reference.py: Stam's stable fluids on a staggered MAC grid,
 * semi-Lagrangian advection (first-order backtrace, bilinear interpolation), Brinkman volume
 * penalisation of the car's plan view (a rounded rectangle rotated by the side-slip angle),
 * inflow at the car's speed, and a pressure projection by geometric multigrid V-cycles
 * (sawtooth cycles: red-black Gauss-Seidel post-smoothing, 4-cell average restriction, bilinear
 * prolongation, dense inverse on the coarsest grid) iterated until max |div u| <= tol * velocityScale. Every operation and its order
 * follow the numpy reference, so the two agree to round-off on identical inputs.
 *
 * Lattice units: cell size 1, time in steps. Speed map: uLat = uLatMax * min(speed, vMax) / vMax
 * (0.8 cells/step at the car's v_max, which the page passes from data.js: the one definition is the
 * car's parameters), cell 0.2 m, the car 4.6 m x 2.0 m = 23 x 10 cells.
 *
 * Classic script: defines window.MphubFlow = { createSolver, createPanel, ... } in a browser and
 * module.exports in node.
 */
(function (root) {
  'use strict';

  var U_LAT_MAX = 0.8;
  var CELL_M = 0.2;
  var SPEED_SCALE = 1.6;   /* speed colours: |u| / inflow speed from 0 to SPEED_SCALE */
  var COARSEST_CELLS = 128;

  function requireNumber(name, value, lo, loOpen) {
    if (typeof value !== 'number' || !isFinite(value) || (loOpen ? !(value > lo) : !(value >= lo))) {
      throw new RangeError(name + ' must be a finite number ' + (loOpen ? '> ' : '>= ') + lo + ', got ' + value);
    }
    return value;
  }

  function latticeInflow(speedMps, vMaxMps, uLatMax) {
    uLatMax = uLatMax === undefined ? U_LAT_MAX : uLatMax;
    requireNumber('speed_mps', speedMps, 0, false);
    requireNumber('vMaxMps (the car\'s v_max)', vMaxMps, 0, true);
    return uLatMax * Math.min(speedMps, vMaxMps) / vMaxMps;
  }

  function numericalViscosity(uLat, dt) {
    dt = dt === undefined ? 1.0 : dt;
    var a = (Math.abs(uLat) * dt) % 1.0;
    return a * (1.0 - a) / (2.0 * dt);
  }

  function effectiveReynoldsNumber(uLat, lengthCells, dt) {
    var nu = numericalViscosity(uLat, dt);
    if (uLat === 0) return 0.0;
    return nu > 0 ? Math.abs(uLat) * lengthCells / nu : Infinity;
  }

  /* Rounded rectangle {cx, cy, halfLength, halfWidth, corner, angle} in cell units. */
  function makeBody(b) {
    ['cx', 'cy', 'halfLength', 'halfWidth', 'corner', 'angle'].forEach(function (k) {
      if (typeof b[k] !== 'number' || !isFinite(b[k])) throw new RangeError('body.' + k + ' must be finite, got ' + b[k]);
    });
    if (!(b.halfLength > 0 && b.halfWidth > 0)) throw new RangeError('body half extents must be > 0');
    if (!(b.corner >= 0 && b.corner <= Math.min(b.halfLength, b.halfWidth))) {
      throw new RangeError('body.corner must lie in [0, min(half extents)], got ' + b.corner);
    }
    return { cx: b.cx, cy: b.cy, halfLength: b.halfLength, halfWidth: b.halfWidth, corner: b.corner, angle: b.angle };
  }

  function carBody(betaRad, nx, ny) {
    requireNumber('beta_rad', Math.abs(betaRad), 0, false);
    nx = nx === undefined ? 128 : nx;
    ny = ny === undefined ? 64 : ny;
    return makeBody({ cx: 0.28 * nx, cy: 0.5 * ny + 0.25, halfLength: 0.5 * 4.6 / CELL_M,
      halfWidth: 0.5 * 2.0 / CELL_M, corner: 0.6 / CELL_M, angle: -betaRad });
  }

  function cylinderBody(diameter, cx, cy) {
    var r = 0.5 * diameter;
    return makeBody({ cx: cx, cy: cy, halfLength: r, halfWidth: r, corner: r, angle: 0.0 });
  }

  function solidFraction(body, x, y, c, s) {
    var dx = x - body.cx;
    var dy = y - body.cy;
    var bx = c * dx + s * dy;
    var by = c * dy - s * dx;
    var qx = Math.abs(bx) - (body.halfLength - body.corner);
    var qy = Math.abs(by) - (body.halfWidth - body.corner);
    var mx = Math.max(qx, 0.0);
    var my = Math.max(qy, 0.0);
    var outside = Math.sqrt(mx * mx + my * my);
    var inside = Math.min(Math.max(qx, qy), 0.0);
    var sd = (outside + inside) - body.corner;
    return Math.min(Math.max(0.5 - sd, 0.0), 1.0);
  }

  function frontalWidth(body) {
    var c = Math.abs(Math.cos(body.angle)), s = Math.abs(Math.sin(body.angle));
    var a = body.halfLength - body.corner, b = body.halfWidth - body.corner, r = body.corner;
    return 2.0 * (a * s + b * c + r);
  }

  /* Bilinear interpolation of f (mx x my, row-major i * my + j) at grid coordinates gx, gy. */
  function sample(f, mx, my, gx, gy) {
    gx = Math.min(Math.max(gx, 0.0), mx - 1.0);
    gy = Math.min(Math.max(gy, 0.0), my - 1.0);
    var fi = Math.min(Math.floor(gx), mx - 2.0);
    var fj = Math.min(Math.floor(gy), my - 2.0);
    var tx = gx - fi;
    var ty = gy - fj;
    var k = fi * my + fj;
    var a = f[k], b = f[k + 1], c = f[k + my], d = f[k + (my + 1)];
    var sy = 1.0 - ty;
    return (1.0 - tx) * (sy * a + ty * b) + tx * (sy * c + ty * d);
  }

  /* One multigrid level: cell-centred Poisson, Neumann left/top/bottom, phi = 0 on the right face.
   * Arrays are padded by one ghost cell on each side (index (i + 1) * (my + 2) + (j + 1)); the
   * ghosts of e stay zero (the boundary conditions sit in d), as in the numpy reference. */
  function makeLevel(mx, my, H) {
    var w = my + 2, n = (mx + 2) * w, d = new Float64Array(n), i, j;
    for (i = 0; i < mx; i++) {
      for (j = 0; j < my; j++) {
        var v = 4.0;
        if (i === 0) v -= 1.0;
        if (j === 0) v -= 1.0;
        if (j === my - 1) v -= 1.0;
        if (i === mx - 1) v += 1.0;
        d[(i + 1) * w + j + 1] = v;
      }
    }
    var invD = new Float64Array(n);
    for (i = 0; i < n; i++) invD[i] = d[i] > 0 ? 1.0 / d[i] : 0.0;
    return { mx: mx, my: my, w: w, H2: H * H, invH2: 1.0 / (H * H), e: new Float64Array(n), f: new Float64Array(n),
      g: new Float64Array(n), r: new Float64Array(n), d: d, invD: invD };
  }

  function smooth(L, sweeps) {
    var mx = L.mx, my = L.my, w = L.w, e = L.e, g = L.g, f = L.f, d = L.invD, H2 = L.H2, i, k, s, colour;
    for (i = 1; i <= mx; i++) for (k = i * w + 1; k <= i * w + my; k++) g[k] = H2 * f[k];
    for (s = 0; s < sweeps; s++) {
      for (colour = 0; colour < 2; colour++) {
        for (i = 0; i < mx; i++) {
          var end = (i + 1) * w + my;
          for (k = (i + 1) * w + 1 + ((i + colour) & 1); k <= end; k += 2) {
            e[k] = ((((e[k - w] + e[k + w]) + e[k - 1]) + e[k + 1]) - g[k]) * d[k];
          }
        }
      }
    }
  }

  /* r = f - (S - d e) (1 / H^2); returns max |r| (NaN if any is NaN, as numpy's max). */
  function residual(L) {
    var mx = L.mx, my = L.my, w = L.w, e = L.e, f = L.f, d = L.d, r = L.r, invH2 = L.invH2, i, k, worst = 0.0, nan = false;
    for (i = 1; i <= mx; i++) {
      var end = i * w + my;
      for (k = i * w + 1; k <= end; k++) {
        var rk = f[k] - ((((e[k - w] + e[k + w]) + e[k - 1]) + e[k + 1]) - d[k] * e[k]) * invH2;
        r[k] = rk;
        var a = Math.abs(rk);
        if (a > worst) worst = a;
        else if (a !== a) nan = true;
      }
    }
    return nan ? NaN : worst;
  }

  function restrictTo(Lf, Lc) {
    var r = Lf.r, wf = Lf.w, wc = Lc.w, mxc = Lc.mx, myc = Lc.my, I, J;
    for (I = 0; I < mxc; I++) {
      for (J = 0; J < myc; J++) {
        var k00 = (2 * I + 1) * wf + 2 * J + 1, k10 = k00 + wf, kc = (I + 1) * wc + J + 1;
        Lc.f[kc] = 0.25 * ((r[k00] + r[k10]) + (r[k00 + 1] + r[k10 + 1]));
        Lc.e[kc] = 0.0;
      }
    }
  }

  /* e_fine += bilinear(e_coarse): fills the coarse ghosts with the homogeneous boundary values
   * (Neumann copies, Dirichlet negatives, corners as in the reference), then zeroes them again. */
  function prolongAdd(Lf, Lc) {
    var ec = Lc.e, mx = Lc.mx, my = Lc.my, w = Lc.w, ef = Lf.e, wf = Lf.w, I, J;
    for (J = 1; J <= my; J++) { ec[J] = ec[w + J]; ec[(mx + 1) * w + J] = -ec[mx * w + J]; }
    for (I = 0; I <= mx + 1; I++) { ec[I * w] = ec[I * w + 1]; ec[I * w + my + 1] = ec[I * w + my]; }
    for (I = 0; I < mx; I++) {
      for (J = 0; J < my; J++) {
        var kc = (I + 1) * w + J + 1, c = ec[kc], c9 = 9.0 * c;
        var xw = 3.0 * ec[kc - w], xe = 3.0 * ec[kc + w], ys = 3.0 * ec[kc - 1], yn = 3.0 * ec[kc + 1];
        var kf = (2 * I + 1) * wf + 2 * J + 1;
        ef[kf] = ef[kf] + 0.0625 * (((c9 + xw) + ys) + ec[kc - w - 1]);
        ef[kf + 1] = ef[kf + 1] + 0.0625 * (((c9 + xw) + yn) + ec[kc - w + 1]);
        ef[kf + wf] = ef[kf + wf] + 0.0625 * (((c9 + xe) + ys) + ec[kc + w - 1]);
        ef[kf + wf + 1] = ef[kf + wf + 1] + 0.0625 * (((c9 + xe) + yn) + ec[kc + w + 1]);
      }
    }
    for (J = 0; J <= my + 1; J++) { ec[J] = 0.0; ec[(mx + 1) * w + J] = 0.0; }
    for (I = 0; I <= mx + 1; I++) { ec[I * w] = 0.0; ec[I * w + my + 1] = 0.0; }
  }

  function operatorMatrix(L) {
    var mx = L.mx, my = L.my, n = mx * my, A = new Float64Array(n * n), i, j;
    for (i = 0; i < mx; i++) {
      for (j = 0; j < my; j++) {
        var r = i * my + j;
        A[r * n + r] = -L.d[(i + 1) * L.w + j + 1] / L.H2;
        if (i > 0) A[r * n + r - my] = 1.0 / L.H2;
        if (i < mx - 1) A[r * n + r + my] = 1.0 / L.H2;
        if (j > 0) A[r * n + r - 1] = 1.0 / L.H2;
        if (j < my - 1) A[r * n + r + 1] = 1.0 / L.H2;
      }
    }
    return A;
  }

  /* Gauss-Jordan inverse without pivoting, the reference's row operations in the same order. */
  function gaussJordanInverse(A, n) {
    var B = Float64Array.from(A), M = new Float64Array(n * n), fac = new Float64Array(n), i, j, k;
    for (i = 0; i < n; i++) M[i * n + i] = 1.0;
    for (k = 0; k < n; k++) {
      var piv = B[k * n + k];
      for (j = 0; j < n; j++) { B[k * n + j] = B[k * n + j] / piv; M[k * n + j] = M[k * n + j] / piv; }
      for (i = 0; i < n; i++) fac[i] = i === k ? 0.0 : B[i * n + k];
      for (i = 0; i < n; i++) {
        var fi = fac[i];
        for (j = 0; j < n; j++) {
          B[i * n + j] = B[i * n + j] - fi * B[k * n + j];
          M[i * n + j] = M[i * n + j] - fi * M[k * n + j];
        }
      }
    }
    return M;
  }

  function createSolver(options) {
    var o = options || {};
    var nx = o.nx === undefined ? 128 : o.nx;
    var ny = o.ny === undefined ? 64 : o.ny;
    if (!(Number.isInteger(nx) && Number.isInteger(ny) && nx >= 8 && ny >= 8 && nx % 4 === 0 && ny % 4 === 0)) {
      throw new RangeError('nx, ny must be integers >= 8 divisible by 4, got ' + nx + ', ' + ny);
    }
    var dt = requireNumber('dt', o.dt === undefined ? 1.0 : o.dt, 0, true);
    var penalty = requireNumber('penalty', o.penalty === undefined ? 1.0e4 : o.penalty, 0, true);
    var tol = requireNumber('tol', o.tol === undefined ? 5.0e-9 : o.tol, 0, true);
    var uRef = requireNumber('u_ref', o.uRef === undefined ? U_LAT_MAX : o.uRef, 0, true);
    var maxCycles = o.maxCycles === undefined ? 40 : o.maxCycles;
    var dyeSpacing = o.dyeSpacing === undefined ? 6 : o.dyeSpacing;
    if (!(Number.isInteger(maxCycles) && maxCycles >= 1 && Number.isInteger(dyeSpacing) && dyeSpacing >= 2)) {
      throw new RangeError('maxCycles >= 1 and dyeSpacing >= 2 must be integers');
    }
    var nu = (nx + 1) * ny, nv = nx * (ny + 1), nc = nx * ny, nyv = ny + 1;
    var S = {
      nx: nx, ny: ny, dt: dt, penalty: penalty, tol: tol, uRef: uRef, maxCycles: maxCycles,
      u: new Float64Array(nu), v: new Float64Array(nv), dye: new Float64Array(nc),
      phi: new Float64Array(nc), phiOld: new Float64Array(nc),
      uIn: 0.0, body: null, steps: 0, cycles: 0, maxDivergence: 0.0, converged: true,
      bodyForce: 0.0, bodyForceY: 0.0, postSweeps: 2
    };
    var un = new Float64Array(nu), vn = new Float64Array(nv), dn = new Float64Array(nc);
    var vu = new Float64Array(nu), uv = new Float64Array(nv);
    var chiU = new Float64Array(nu), chiV = new Float64Array(nv), chiC = new Float64Array(nc);
    var facU = new Float64Array(nu), facV = new Float64Array(nv), divBuf = new Float64Array(nc);
    var inlet = new Float64Array(ny), j0;
    for (j0 = 0; j0 < ny; j0++) inlet[j0] = (j0 % dyeSpacing) === Math.floor(dyeSpacing / 2) ? 1.0 : 0.0;

    var levels = [makeLevel(nx, ny, 1.0)], mx = nx, my = ny, H = 1.0;
    while (mx * my > COARSEST_CELLS && mx % 2 === 0 && my % 2 === 0) {
      mx = mx / 2; my = my / 2; H = 2.0 * H;
      levels.push(makeLevel(mx, my, H));
    }
    if (mx * my > COARSEST_CELLS) {
      throw new RangeError('nx x ny = ' + nx + ' x ' + ny + ' halves to a ' + mx + ' x ' + my +
        ' coarsest grid; it must reach <= ' + COARSEST_CELLS + ' cells (e.g. 128 x 64)');
    }
    var coarse = levels[levels.length - 1], ncoarse = coarse.mx * coarse.my;
    var coarseInverse = gaussJordanInverse(operatorMatrix(coarse), ncoarse);
    var coarseRhs = new Float64Array(ncoarse);

    S.levels = levels;
    S.chiU = chiU; S.chiV = chiV; S.chiC = chiC;

    S.setInflow = function (uIn) {
      S.uIn = requireNumber('u_in', uIn, 0, false);
    };

    S.setBody = function (body) {
      var i, j, k;
      if (body === null || body === undefined) {
        chiU.fill(0.0); chiV.fill(0.0); chiC.fill(0.0);
        S.body = null;
      } else {
        var b = makeBody(body), c = Math.cos(b.angle), s = Math.sin(b.angle);
        for (i = 0; i <= nx; i++) for (j = 0; j < ny; j++) chiU[i * ny + j] = solidFraction(b, i + 0.0, j + 0.5, c, s);
        for (i = 0; i < nx; i++) for (j = 0; j <= ny; j++) chiV[i * nyv + j] = solidFraction(b, i + 0.5, j + 0.0, c, s);
        for (i = 0; i < nx; i++) for (j = 0; j < ny; j++) chiC[i * ny + j] = solidFraction(b, i + 0.5, j + 0.5, c, s);
        S.body = b;
      }
      for (k = 0; k < nu; k++) facU[k] = 1.0 / (1.0 + penalty * chiU[k]);
      for (k = 0; k < nv; k++) facV[k] = 1.0 / (1.0 + penalty * chiV[k]);
    };

    S.velocityScale = function () { return Math.max(S.uIn, 0.01 * uRef); };

    S.advect = function () {
      var u = S.u, v = S.v, dye = S.dye, i, j, k, iw, ie, js, jn, xb, yb;
      for (i = 0; i <= nx; i++) {
        iw = i > 0 ? i - 1 : 0; ie = i < nx ? i : nx - 1;
        for (j = 0; j < ny; j++) {
          vu[i * ny + j] = 0.25 * ((v[iw * nyv + j] + v[iw * nyv + j + 1]) + (v[ie * nyv + j] + v[ie * nyv + j + 1]));
        }
      }
      for (i = 0; i < nx; i++) {
        for (j = 0; j <= ny; j++) {
          js = j > 0 ? j - 1 : 0; jn = j < ny ? j : ny - 1;
          uv[i * nyv + j] = 0.25 * ((u[i * ny + js] + u[(i + 1) * ny + js]) + (u[i * ny + jn] + u[(i + 1) * ny + jn]));
        }
      }
      for (i = 0; i <= nx; i++) {
        for (j = 0; j < ny; j++) {
          k = i * ny + j;
          xb = (i + 0.0) - dt * u[k];
          yb = (j + 0.5) - dt * vu[k];
          un[k] = sample(u, nx + 1, ny, xb, yb - 0.5);
        }
      }
      for (i = 0; i < nx; i++) {
        for (j = 0; j <= ny; j++) {
          k = i * nyv + j;
          xb = (i + 0.5) - dt * uv[k];
          yb = (j + 0.0) - dt * v[k];
          vn[k] = sample(v, nx, nyv, xb - 0.5, yb);
        }
      }
      for (i = 0; i < nx; i++) {
        for (j = 0; j < ny; j++) {
          k = i * ny + j;
          var uc = 0.5 * (u[k] + u[k + ny]);
          var vc = 0.5 * (v[i * nyv + j] + v[i * nyv + j + 1]);
          xb = (i + 0.5) - dt * uc;
          yb = (j + 0.5) - dt * vc;
          dn[k] = sample(dye, nx, ny, xb - 0.5, yb - 0.5);
        }
      }
      var t;
      t = S.u; S.u = un; un = t;
      t = S.v; S.v = vn; vn = t;
      t = S.dye; S.dye = dn; dn = t;
    };

    S.applyBoundaries = function () {
      var j, i;
      for (j = 0; j < ny; j++) S.u[j] = S.uIn;
      for (i = 0; i < nx; i++) { S.v[i * nyv] = 0.0; S.v[i * nyv + ny] = 0.0; }
      for (j = 0; j < ny; j++) S.dye[j] = inlet[j];
    };

    S.penalise = function () {
      var u = S.u, v = S.v, k, du, fx = 0.0, fy = 0.0;
      for (k = 0; k < nu; k++) { du = u[k] - u[k] * facU[k]; u[k] = u[k] - du; fx += du; }
      for (k = 0; k < nv; k++) { du = v[k] - v[k] * facV[k]; v[k] = v[k] - du; fy += du; }
      S.bodyForce = fx / dt;
      S.bodyForceY = fy / dt;
      for (k = 0; k < nc; k++) S.dye[k] = S.dye[k] * (1.0 - chiC[k]);
    };

    /* Writes (u_E - u_W) + (v_N - v_S) into out (length nx * ny); returns max |div|. */
    S.divergence = function (out) {
      var u = S.u, v = S.v, i, j, k, worst = 0.0;
      for (i = 0; i < nx; i++) {
        for (j = 0; j < ny; j++) {
          k = i * ny + j;
          var dv = (u[k + ny] - u[k]) + (v[i * nyv + j + 1] - v[i * nyv + j]);
          if (out) out[k] = dv;
          var a = Math.abs(dv);
          if (a > worst || a !== a) worst = a !== a ? Infinity : a;
        }
      }
      return worst;
    };

    /* Sawtooth V-cycle on level k whose residual is in levels[k].r (see the reference). */
    function vCycle(k) {
      var L = levels[k];
      if (k === levels.length - 1) {
        var n = ncoarse, r, c, cw = L.w, cmy = L.my, fl = coarseRhs, ci, cj;
        for (ci = 0; ci < L.mx; ci++) for (cj = 0; cj < cmy; cj++) fl[ci * cmy + cj] = L.f[(ci + 1) * cw + cj + 1];
        for (r = 0; r < n; r++) {
          var acc = 0.0, row = r * n;
          for (c = 0; c < n; c++) acc += coarseInverse[row + c] * fl[c];
          L.e[(Math.floor(r / cmy) + 1) * cw + (r % cmy) + 1] = acc;
        }
        return;
      }
      var C = levels[k + 1];
      restrictTo(L, C);
      C.r.set(C.f);  /* the residual of a zero guess is the right-hand side */
      vCycle(k + 1);
      prolongAdd(L, C);
      smooth(L, S.postSweeps);
    }

    S.solvePressure = function () {
      var fine = levels[0], w = fine.w, i, j, k;
      S.divergence(divBuf);
      for (i = 0; i < nx; i++) {
        for (j = 0; j < ny; j++) {
          k = i * ny + j;
          fine.f[(i + 1) * w + j + 1] = divBuf[k];
          fine.e[(i + 1) * w + j + 1] = 2.0 * S.phi[k] - S.phiOld[k];
        }
      }
      var limit = tol * S.velocityScale(), cycles = 0, res;
      for (;;) {
        res = residual(fine);
        if (!(res > limit) || cycles >= maxCycles) break;
        vCycle(0);
        cycles += 1;
      }
      var t = S.phiOld; S.phiOld = S.phi; S.phi = t;
      for (i = 0; i < nx; i++) for (j = 0; j < ny; j++) S.phi[i * ny + j] = fine.e[(i + 1) * w + j + 1];
      S.converged = res <= limit;
      return cycles;
    };

    S.project = function () {
      S.cycles = S.solvePressure();
      var u = S.u, v = S.v, p = S.phi, i, j;
      for (i = 1; i < nx; i++) for (j = 0; j < ny; j++) u[i * ny + j] = u[i * ny + j] - (p[i * ny + j] - p[(i - 1) * ny + j]);
      for (j = 0; j < ny; j++) {
        var pl = p[(nx - 1) * ny + j];
        u[nx * ny + j] = u[nx * ny + j] - (-pl - pl);
      }
      for (i = 0; i < nx; i++) for (j = 1; j < ny; j++) v[i * nyv + j] = v[i * nyv + j] - (p[i * ny + j] - p[i * ny + j - 1]);
    };

    S.step = function (project) {
      S.advect();
      S.applyBoundaries();
      S.penalise();
      if (project !== false) S.project();
      S.maxDivergence = S.divergence(null);
      S.steps += 1;
    };

    S.kineticEnergy = function () {
      var k, e = 0.0, f = 0.0;
      for (k = 0; k < nu; k++) e += S.u[k] * S.u[k];
      for (k = 0; k < nv; k++) f += S.v[k] * S.v[k];
      return 0.5 * (e + f);
    };

    S.setInflow(o.uIn === undefined ? U_LAT_MAX : o.uIn);
    S.setBody(o.body === undefined ? null : o.body);
    for (j0 = 0; j0 < ny; j0++) S.u[j0] = S.uIn;
    for (var k0 = ny; k0 < nu; k0++) S.u[k0] = S.uIn * (1.0 - chiU[k0]);
    return S;
  }

  /* ------------------------------------------------------------------ browser panel */

  function now() {
    return (typeof performance !== 'undefined' && performance.now) ? performance.now() : Date.now();
  }

  /* 256-entry colour table: dark blue -> cyan -> yellow -> red (no allocation per pixel). */
  var COLOURS = (function () {
    var table = new Uint8ClampedArray(256 * 3), n, t, r, g, b, s;
    for (n = 0; n < 256; n++) {
      t = n / 255;
      if (t < 0.33) { s = t / 0.33; r = 10; g = 20 + 150 * s; b = 80 + 150 * s; }
      else if (t < 0.66) { s = (t - 0.33) / 0.33; r = 10 + 235 * s; g = 170 + 60 * s; b = 230 - 190 * s; }
      else { s = (t - 0.66) / 0.34; r = 245; g = 230 - 190 * s; b = 40 - 20 * s; }
      table[3 * n] = r; table[3 * n + 1] = g; table[3 * n + 2] = b;
    }
    return table;
  })();

  function colourIndex(t) {
    return t !== t ? 0 : 3 * Math.round(255 * (t < 0 ? 0 : (t > 1 ? 1 : t)));
  }

  function createPanel(canvas, options) {
    var o = options || {};
    var nx = o.nx === undefined ? 128 : o.nx, ny = o.ny === undefined ? 64 : o.ny;
    var vMax = requireNumber('options.vMaxMps (the car\'s v_max, from data.js)', o.vMaxMps, 0, true);
    var uLatMax = o.uLatMax === undefined ? U_LAT_MAX : o.uLatMax;
    var stepsPerSecond = o.stepsPerSecond === undefined ? 60 : o.stepsPerSecond;
    var budgetMs = o.budgetMs === undefined ? 5.0 : o.budgetMs;
    var maxStepsPerFrame = o.maxStepsPerFrame === undefined ? 2 : o.maxStepsPerFrame;
    var mode = o.mode === undefined ? 'speed' : o.mode;
    if (mode !== 'speed' && mode !== 'vorticity') throw new RangeError("mode must be 'speed' or 'vorticity', got " + mode);
    var solver = createSolver({ nx: nx, ny: ny, uIn: 0.0, uRef: uLatMax, body: carBody(0.0, nx, ny) });
    var beta = 0.0, accumulated = 0.0, msHistory = [], lastMs = 0.0, speedMps = 0.0;
    var lengthCells = 4.6 / CELL_M;
    var ctx = canvas && canvas.getContext ? canvas.getContext('2d') : null;
    var off = null, offCtx = null, img = null;
    if (ctx && typeof document !== 'undefined') {
      off = document.createElement('canvas');
      off.width = nx; off.height = ny;
      offCtx = off.getContext('2d');
      img = offCtx.createImageData(nx, ny);
    }

    function msPerStep() {
      if (msHistory.length === 0) return lastMs;
      var s = msHistory.slice().sort(function (a, b) { return a - b; });
      return s[Math.floor(s.length / 2)];
    }

    var panel = {
      solver: solver,
      setMode: function (m) {
        if (m !== 'speed' && m !== 'vorticity') throw new RangeError("mode must be 'speed' or 'vorticity'");
        mode = m;
      },
      /* Advance in real time: stepsPerSecond solver steps per second of dt_s, within budgetMs. */
      update: function (speed_mps, beta_rad, dt_s) {
        requireNumber('speed_mps', speed_mps, 0, false);
        requireNumber('|beta_rad|', Math.abs(beta_rad), 0, false);
        requireNumber('dt_s', dt_s, 0, false);
        speedMps = speed_mps;
        solver.setInflow(latticeInflow(speed_mps, vMax, uLatMax));
        var b = Math.max(-1.2, Math.min(1.2, beta_rad));
        if (Math.abs(b - beta) > 0.005) { beta = b; solver.setBody(carBody(beta, nx, ny)); }
        accumulated = Math.min(accumulated + dt_s * stepsPerSecond, maxStepsPerFrame);
        var t0 = now(), done = 0;
        while (accumulated >= 1.0 && done < maxStepsPerFrame && (done === 0 || now() - t0 < budgetMs)) {
          var t1 = now();
          solver.step();
          lastMs = now() - t1;
          msHistory.push(lastMs);
          if (msHistory.length > 120) msHistory.shift();
          accumulated -= 1.0;
          done += 1;
        }
        return done;
      },
      stats: function () {
        return { nx: nx, ny: ny, msPerStep: msPerStep(), maxDivergence: solver.maxDivergence,
          velocityScale: solver.velocityScale(), steps: solver.steps, cycles: solver.cycles,
          converged: solver.converged, reynolds: panel.reynolds(), uLattice: solver.uIn,
          speedMps: speedMps, betaRad: beta };
      },
      reynolds: function () { return effectiveReynoldsNumber(solver.uIn, lengthCells, solver.dt); },
      /* The on-screen honesty label (Re on the car length, numerical viscosity estimate). */
      label: function () {
        var re = panel.reynolds();
        return '2D, model Reynolds number Re = ' + (isFinite(re) ? String(Math.round(re)) : '\u221e') + ', qualitative';
      },
      /* The speed colour scale's top: |u| / inflow speed at the hottest colour. */
      scaleMax: function () { return SPEED_SCALE; },
      /* The colour scale as a horizontal strip on its own canvas (speed mode: 0 .. scaleMax()). */
      drawScale: function (scaleCanvas) {
        var c = scaleCanvas && scaleCanvas.getContext ? scaleCanvas.getContext('2d') : null, x;
        if (!c) return;
        for (x = 0; x < scaleCanvas.width; x++) {
          var ci = colourIndex(x / (scaleCanvas.width - 1));
          c.fillStyle = 'rgb(' + COLOURS[ci] + ',' + COLOURS[ci + 1] + ',' + COLOURS[ci + 2] + ')';
          c.fillRect(x, 0, 1, scaleCanvas.height);
        }
      },
      /* Draw the field; mirrored (air from the right) when the car reverses. */
      draw: function (mirrored) {
        if (!ctx || !img) return;
        var data = img.data, u = solver.u, v = solver.v, dye = solver.dye, chi = solver.chiC;
        var scale = Math.max(solver.uIn, 1e-6), nyv = ny + 1, i, j;
        for (i = 0; i < nx; i++) {
          for (j = 0; j < ny; j++) {
            var k = i * ny + j, val;
            if (mode === 'speed') {
              var uc = 0.5 * (u[k] + u[k + ny]), vc = 0.5 * (v[i * nyv + j] + v[i * nyv + j + 1]);
              val = Math.sqrt(uc * uc + vc * vc) / (SPEED_SCALE * scale);
            } else {
              var ii = Math.min(Math.max(i, 1), nx - 1), jj = Math.min(Math.max(j, 1), ny - 1);
              var w = (v[ii * nyv + jj] - v[(ii - 1) * nyv + jj]) - (u[ii * ny + jj] - u[ii * ny + jj - 1]);
              val = 0.5 + w / (0.8 * scale);
            }
            var ci = colourIndex(val), dy = Math.min(1.0, Math.max(0.0, dye[k])) * 0.85, sol = chi[k];
            var p = 4 * ((ny - 1 - j) * nx + i);
            data[p] = (COLOURS[ci] * (1 - dy) + 255 * dy) * (1 - sol) + 60 * sol;
            data[p + 1] = (COLOURS[ci + 1] * (1 - dy) + 255 * dy) * (1 - sol) + 60 * sol;
            data[p + 2] = (COLOURS[ci + 2] * (1 - dy) + 255 * dy) * (1 - sol) + 66 * sol;
            data[p + 3] = 255;
          }
        }
        offCtx.putImageData(img, 0, 0);
        ctx.save();
        ctx.imageSmoothingEnabled = true;
        if (mirrored) { ctx.save(); ctx.translate(canvas.width, 0); ctx.scale(-1, 1); }
        ctx.drawImage(off, 0, 0, canvas.width, canvas.height);
        if (mirrored) ctx.restore();
        var fs = Math.max(10, Math.round(canvas.height / 16));
        ctx.font = fs + 'px sans-serif';
        ctx.fillStyle = 'rgba(0,0,0,0.55)';
        var label = panel.label();
        ctx.fillRect(0, 0, ctx.measureText(label).width + 12, fs + 8);
        ctx.fillStyle = '#fff';
        ctx.fillText(label, 6, fs + 1);
        var legend = (mode === 'speed' ? 'air speed' : 'vorticity') + ', car frame, air ' + (mirrored ? '\u2190' : '\u2192');
        ctx.fillStyle = 'rgba(0,0,0,0.55)';
        ctx.fillRect(0, canvas.height - fs - 8, ctx.measureText(legend).width + 12, fs + 8);
        ctx.fillStyle = '#fff';
        ctx.fillText(legend, 6, canvas.height - 6);
        ctx.restore();
      }
    };
    return panel;
  }

  var api = {
    createSolver: createSolver, createPanel: createPanel, carBody: carBody, cylinderBody: cylinderBody,
    frontalWidth: frontalWidth, latticeInflow: latticeInflow, numericalViscosity: numericalViscosity,
    effectiveReynoldsNumber: effectiveReynoldsNumber,
    internals: { smooth: smooth, residual: residual, restrictTo: restrictTo, prolongAdd: prolongAdd, sample: sample },
    U_LAT_MAX: U_LAT_MAX, CELL_M: CELL_M, SPEED_SCALE: SPEED_SCALE
  };
  if (typeof module !== 'undefined' && module.exports) module.exports = api;
  if (typeof window !== 'undefined') window.MphubFlow = api;
})(this);
