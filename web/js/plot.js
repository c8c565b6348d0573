// Charts: uPlot for lines and scatter, a canvas heat map for maps over a grid.
/* global uPlot */

import { h, fmt } from './dom.js';

/** uPlot axes with our number format. */
function axes(xLabel, yLabel) {
  const values = (u, splits) => splits.map(fmt);
  return [{ label: xLabel, values }, { label: yLabel, size: 70, values }];
}

function widthOf(el) {
  return Math.max(260, Math.min(el.clientWidth || 600, 1100));
}

/** Keeps a uPlot as wide as its container. */
function fit(el, u, height) {
  const ro = new ResizeObserver(() => u.setSize({ width: widthOf(el), height }));
  ro.observe(el);
  return u;
}

/**
 * A live line chart of metrics against the report number, or against the metric `xKey` when a
 * report has it (sr and ivs: the generation). `push(metrics)` appends one report (an object
 * name -> value); series appear for the names in `names` (or in the first report). Both axes
 * are labelled (`yLabel`, default the names charted).
 */
export function liveChart(el, { names = null, xLabel = 'progress report', xKey = null, yLabel = '', height = 240 } = {}) {
  let u = null;
  let keys = names;
  const data = [];
  return {
    push(metrics) {
      if (!metrics) return;
      // Reports without any charted metric (e.g. progress inside a generation) would only break the lines.
      if (keys && !keys.some((k) => typeof metrics[k] === 'number')) return;
      if (!keys) {
        keys = Object.keys(metrics).filter((k) => typeof metrics[k] === 'number');
        if (!keys.length) { keys = null; return; }
      }
      if (!u) {
        data.push([], ...keys.map(() => []));
        const colors = ['#1f6feb', '#d97706', '#16a34a', '#9333ea', '#dc2626'];
        u = fit(el, new uPlot({
          width: widthOf(el), height,
          scales: { x: { time: false } },
          axes: axes(xLabel, yLabel || keys.join(', ')),
          series: [{ label: xLabel }, ...keys.map((k, i) => ({ label: k, stroke: colors[i % colors.length], width: 2 }))],
        }, data, el), height);
      }
      // x must not decrease (uPlot wants it sorted).
      const x = xKey && typeof metrics[xKey] === 'number' ? metrics[xKey] : data[0].length + 1;
      data[0].push(Math.max(x, data[0].length ? data[0][data[0].length - 1] : -Infinity));
      keys.forEach((k, i) => data[i + 1].push(typeof metrics[k] === 'number' ? metrics[k] : null));
      u.setData(data);
      el.dataset.points = data[0].length; // reports charted so far
      el.dataset.xLabel = xLabel;
      el.dataset.yLabel = yLabel || keys.join(', ');
    },
    get points() { return data.length ? data[0].length : 0; },
  };
}

/**
 * Lines of y against a shared x: series = [{label, values, color?, dash?}]. Charts with the same
 * `sync` key share the cursor (and a zoom on x).
 */
export function lineChart(el, { x, series, xLabel, yLabel, height = 280, points = false, integerX = false, sync = null, logY = false }) {
  const colors = ['#1f6feb', '#d97706', '#16a34a', '#9333ea', '#dc2626', '#0891b2'];
  const ax = axes(xLabel, yLabel);
  if (integerX) ax[0].incrs = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000];
  const u = new uPlot({
    width: widthOf(el), height,
    // A log y axis when asked and every value is positive (errors spanning decades).
    scales: { x: { time: false }, ...(logY && series.every((s) => s.values.every((v) => v === null || v > 0)) ? { y: { distr: 3 } } : {}) },
    axes: ax,
    series: [{ label: xLabel }, ...series.map((s, i) => ({
      label: s.label, stroke: s.color || colors[i % colors.length], width: 2, dash: s.dash,
      points: { show: points },
    }))],
    ...(sync ? { cursor: { sync: { key: sync } } } : {}),
  }, [x, ...series.map((s) => s.values)], el);
  return fit(el, u, height);
}

/**
 * A scatter plot of one or more point sets: sets = [{label, xs, ys, color}]. uPlot wants one
 * ascending x: the sets are merged on it with gaps. `identity` adds the line y = x.
 */
export function scatter(el, sets, { xLabel, yLabel, height = 340, identity = false, zero = false }) {
  const colors = ['#1f6feb', '#d97706', '#16a34a', '#9333ea'];
  const rows = [];
  sets.forEach((s, k) => s.xs.forEach((x, i) => {
    const y = s.ys[i];
    if (Number.isFinite(x) && Number.isFinite(y)) rows.push([x, k, y]);
  }));
  rows.sort((a, b) => a[0] - b[0]);
  const x = rows.map((r) => r[0]);
  const data = [x, ...sets.map((_, k) => rows.map((r) => (r[1] === k ? r[2] : null)))];
  const series = [{ label: xLabel }, ...sets.map((s, k) => {
    const c = s.color || colors[k % colors.length];
    return { label: s.label, stroke: c, paths: () => null, points: { show: true, size: 6, fill: c + '99', stroke: c } };
  })];
  if (identity) {
    data.push(x.slice());
    series.push({ label: 'y = x', stroke: '#888', dash: [4, 4], width: 1, points: { show: false } });
  }
  if (zero) { // residual plots: the line y = 0
    data.push(x.map(() => 0));
    series.push({ label: 'y = 0', stroke: '#888', dash: [4, 4], width: 1, points: { show: false } });
  }
  const u = new uPlot({
    width: widthOf(el), height,
    scales: { x: { time: false } },
    axes: axes(xLabel, yLabel),
    series,
    cursor: { points: { size: 8 } },
  }, data, el);
  return fit(el, u, height);
}

// A perceptual blue-green-yellow ramp (viridis anchors).
const RAMP = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
function colour(t) {
  const x = Math.min(1, Math.max(0, t)) * (RAMP.length - 1);
  const i = Math.min(RAMP.length - 2, Math.floor(x));
  const f = x - i;
  const c = RAMP[i].map((v, k) => Math.round(v + f * (RAMP[i + 1][k] - v)));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

/**
 * A heat map of `grid[j][i]` at (xAxis[i], yAxis[j]) (null: no value) with the points drawn
 * on top, axes, and a colour bar. Returns the canvas.
 */
export function heatMap(el, { grid, xAxis, yAxis, points = [], xLabel, yLabel, title, yScale = 1, yUnit = '' }) {
  const W = 560, H = 400, left = 70, right = 90, top = 24, bottom = 50;
  const dpr = window.devicePixelRatio || 1;
  const canvas = h('canvas', { width: W * dpr, height: H * dpr, role: 'img', 'aria-label': title || 'heat map' });
  canvas.style.width = W + 'px';
  canvas.style.maxWidth = '100%';
  const g = canvas.getContext('2d');
  g.scale(dpr, dpr);
  const pw = W - left - right, ph = H - top - bottom;
  const xs = xAxis, ys = yAxis;
  const x0 = xs[0], x1 = xs[xs.length - 1], y0 = ys[0], y1 = ys[ys.length - 1];
  const px = (x) => left + ((x - x0) / (x1 - x0 || 1)) * pw;
  const py = (y) => top + ph - ((y - y0) / (y1 - y0 || 1)) * ph;
  let lo = Infinity, hi = -Infinity;
  for (const row of grid) for (const v of row) if (v !== null && Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!Number.isFinite(lo)) { lo = 0; hi = 1; }
  const span = hi - lo || 1;
  g.fillStyle = '#fff';
  g.fillRect(0, 0, W, H);
  g.fillStyle = '#eceff3';
  g.fillRect(left, top, pw, ph);
  // Cells: each grid node paints the rectangle halfway to its neighbours.
  const edge = (a, k) => (k <= 0 ? a[0] : k >= a.length ? a[a.length - 1] : (a[k - 1] + a[k]) / 2);
  for (let j = 0; j < ys.length; j++) {
    for (let i = 0; i < xs.length; i++) {
      const v = grid[j]?.[i];
      if (v === null || v === undefined || !Number.isFinite(v)) continue;
      g.fillStyle = colour((v - lo) / span);
      const xa = px(edge(xs, i)), xb = px(edge(xs, i + 1));
      const ya = py(edge(ys, j + 1)), yb = py(edge(ys, j));
      g.fillRect(xa, ya, xb - xa + 0.5, yb - ya + 0.5);
    }
  }
  // Base points.
  g.strokeStyle = '#fff';
  g.fillStyle = '#d62728';
  g.lineWidth = 1.5;
  for (const [x, y] of points) {
    g.beginPath();
    g.arc(px(x), py(y), 4, 0, 2 * Math.PI);
    g.fill();
    g.stroke();
  }
  // Axes.
  g.strokeStyle = '#5b6475';
  g.lineWidth = 1;
  g.strokeRect(left, top, pw, ph);
  g.fillStyle = '#1d2330';
  g.font = '12px system-ui, sans-serif';
  g.textAlign = 'center';
  for (let k = 0; k <= 4; k++) {
    const x = x0 + ((x1 - x0) * k) / 4;
    g.fillText(fmt(x), px(x), top + ph + 16);
    const y = y0 + ((y1 - y0) * k) / 4;
    g.save();
    g.textAlign = 'right';
    g.fillText(fmt(y * yScale), left - 6, py(y) + 4);
    g.restore();
  }
  g.fillText(xLabel, left + pw / 2, H - 12);
  g.save();
  g.translate(16, top + ph / 2);
  g.rotate(-Math.PI / 2);
  g.fillText(yLabel + (yUnit ? ` [${yUnit}]` : ''), 0, 0);
  g.restore();
  if (title) { g.font = '600 13px system-ui, sans-serif'; g.fillText(title, left + pw / 2, 15); }
  // Colour bar.
  const bx = W - right + 18, bw = 14;
  for (let k = 0; k < ph; k++) {
    g.fillStyle = colour(1 - k / ph);
    g.fillRect(bx, top + k, bw, 1.5);
  }
  g.strokeRect(bx, top, bw, ph);
  g.font = '11px system-ui, sans-serif';
  g.textAlign = 'left';
  g.fillStyle = '#1d2330';
  g.fillText(fmt(hi), bx + bw + 4, top + 8);
  g.fillText(fmt((hi + lo) / 2), bx + bw + 4, top + ph / 2 + 4);
  g.fillText(fmt(lo), bx + bw + 4, top + ph);
  el.append(canvas);
  return canvas;
}
