// qss: quasi-static scaling (thesis 5.2). Result: base maps over (c_m, p_mf) and correction-factor ranges.

import { h, fmt, downloadButton } from '../dom.js';
import { download } from '../api.js';
import { heatMap } from '../plot.js';

export default {
  kind: 'qss',
  title: 'Quasi-static scaling',
  summary: 'Builds the base maps over the operating point (mean piston speed c_m, fuel mean effective pressure p_mf) from the base-map rows and forms the correction factors gamma = u / u0 of every other row (thesis 5.2).',
  datasets: { help: 'One static dataset with a base_map column (1 = base-map point).' },
  metric: null,
  layout: ['outputs', 'candidates', 'grid'],
  render(result, el, { job } = {}) {
    const maps = result.maps || [];
    if (job) {
      const path = (format) => `/jobs/${encodeURIComponent(job.id)}/base_maps?format=${format}`;
      el.append(h('p', { class: 'downloads' }, 'Base maps over n_e [rpm] × q_inj [mg/stroke]: ',
        downloadButton('CSV', path('csv'), `${job.id}_base_maps.csv`, download), ' ',
        downloadButton('DCM (KENNFELD)', path('dcm'), `${job.id}_base_maps.dcm`, download)));
    }
    el.append(h('p', {}, `${result.base_rows} base-map rows of ${result.rows}; ${result.points.length} distinct base points, ${result.triangles.length} triangles. Derived dataset: ${result.dataset}.`));
    if (result.skipped?.length) {
      el.append(h('p', { class: 'small muted' }, 'Skipped: ', result.skipped.map((s) => `${s.column} (${s.reason})`).join('; ')));
    }
    const plot = h('div', { class: 'heat', 'data-plot': 'qss-map' });
    const tabs = h('div', { class: 'tabs', role: 'group', 'aria-label': 'Base map' });
    const show = (m) => {
      plot.replaceChildren();
      for (const b of tabs.children) b.setAttribute('aria-pressed', String(b.dataset.column === m.column));
      heatMap(plot, {
        grid: m.grid, xAxis: result.grid.c_m, yAxis: result.grid.p_mf, points: result.points,
        xLabel: 'c_m [m/s]', yLabel: 'p_mf', yUnit: 'bar', yScale: 1e-5,
        title: `${m.base_column}: base map of ${m.column}${m.shift ? ` (shifted by ${m.shift})` : ''}`,
      });
      plot.append(h('p', { class: 'legend' }, `Red dots: base-map points. Grey: outside their hull. ${m.gamma_column} ranges ${fmt(m.gamma_min)} … ${fmt(m.gamma_max)}.`));
    };
    for (const m of maps) tabs.append(h('button', { type: 'button', 'data-column': m.column, onclick: () => show(m) }, m.column));
    el.append(tabs, plot);
    if (maps.length) show(maps.find((m) => m.column === 'nox') || maps[0]);
    el.append(h('h3', {}, 'Correction factors'), h('div', { class: 'scroll' }, h('table', {},
      h('thead', {}, h('tr', {}, h('th', {}, 'source'), h('th', {}, 'base map'), h('th', {}, 'factor'), h('th', { class: 'num' }, 'min'), h('th', { class: 'num' }, 'max'))),
      h('tbody', {}, maps.map((m) => h('tr', {}, h('td', {}, m.column), h('td', {}, m.base_column), h('td', {}, m.gamma_column),
        h('td', { class: 'num' }, fmt(m.gamma_min)), h('td', { class: 'num' }, fmt(m.gamma_max))))))));
  },
};
