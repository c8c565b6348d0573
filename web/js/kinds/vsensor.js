// vsensor: a raw emission model as a virtual sensor on a transient (thesis 6): the charge is
// estimated from the gas-path signals, the model predicts NOx and PM at every sample. Result:
// measured, estimated and quasi-static curves of every signal and their error figures.

import { h, fmt, producedButtons } from '../dom.js';
import { download } from '../api.js';
import { lineChart } from '../plot.js';
import { modelsOf } from '../models.js';

/** A readable unit for a signal: mass flows in g/s or mg/s, cylinder charges in mg. */
function displayUnit(unit, values) {
  const peak = Math.max(0, ...values.filter(Number.isFinite).map(Math.abs));
  if (unit === 'kg/s') return peak >= 1e-3 ? { unit: 'g/s', scale: 1e3 } : { unit: 'mg/s', scale: 1e6 };
  if (unit === 'kg') return peak >= 1e-3 ? { unit: 'g', scale: 1e3 } : { unit: 'mg', scale: 1e6 };
  return { unit, scale: 1 };
}

const pct = (x) => (Number.isFinite(x) ? `${(100 * x).toFixed(1)} %` : '–');

export default {
  kind: 'vsensor',
  title: 'Virtual sensor',
  summary: 'Runs a raw emission model as a virtual sensor on a measured transient (thesis 6): the cylinder charge (EGR mass flow, burnt-gas fraction, charge mass) is estimated from the gas-path signals with a filtered pressure derivative, and the model predicts NOx and PM at every sample. Each signal is shown measured, estimated and quasi-static (the base map alone), with the error figures (Fig. 6.6-6.12).',
  datasets: { help: 'One transient dataset with engine metadata and the columns t, n_e, m_f, m_ia, p_2, temp_2, p_3, temp_3, lambda and those the model needs (e.g. a test-bench load step).' },
  metric: null,
  layout: ['model', 'combustion_model', 'engine', 'filter_window_s', 'output_rate_hz'],
  fields: {
    model: { type: 'enum', required: true, default: null,
      options: ({ models }) => modelsOf(models, 'emission').map((m) => ({ value: m.id, label: `${m.name} (${m.id})` })),
      help: 'The raw emission model (create one on the Models page from a qss and an sr job).' },
    // Shown once the server lists combustion models; left out (and not sent) otherwise.
    combustion_model: { type: 'enum', default: '', when: ({ models }) => modelsOf(models, 'combustion').length > 0,
      options: ({ models }) => [{ value: '', label: '(none)' }, ...modelsOf(models, 'combustion').map((m) => ({ value: m.id, label: `${m.name} (${m.id})` }))],
      help: 'Optional, where the server offers combustion models: estimates the combustion signals (phi_b50, …) instead of taking them as measured. (none): measured combustion columns are used.' },
    // The form always names a built-in engine (the API also takes inline `charge` constants).
    engine: { type: 'enum', options: ['light_duty', 'heavy_duty'], default: 'light_duty', required: true, help: 'Gas-path constants (volumes, gas constants, valve delays) of a built-in engine for the charge estimate.' },
    filter: { hidden: true },
  },
  local: [
    { name: 'filter_window_s', label: 'filter window [s]', type: 'number', default: 0.1, field: 'params.filter', help: 'Window of the pressure-derivative filter, 0.02 to 2 s: the lag bound of an EGR step.' },
  ],
  /** The engine follows the chosen dataset: the built-in engine whose metadata it carries. */
  wire(inputs, { engines }, { dsSel, datasets }) {
    const engine = inputs.get('engine');
    const follow = () => {
      const meta = datasets.find((d) => d.id === dsSel.value)?.meta;
      const match = meta && engines.find((e) => e.name === meta.name || e.meta?.name === meta.name);
      if (match) engine.value = match.name;
    };
    dsSel.addEventListener('change', follow);
    follow();
  },
  toParams({ filter_window_s, combustion_model, ...rest }) {
    const params = { ...rest };
    if (combustion_model) params.combustion_model = combustion_model;
    if (filter_window_s !== 0.1) params.filter = { window_s: filter_window_s };
    return params;
  },
  render(result, el) {
    const t = result.t;
    el.append(h('p', {}, `${result.rows} samples every ${fmt(result.sample_period)} s; the curves keep every ${result.decimation}. sample (${t.length} points). `,
      'Signals: ', result.signals.map((s) => s.name).join(', '), '.'));
    el.append(producedButtons(result, download));
    const units = new Map(result.signals.map((s) => [s.name, displayUnit(s.unit, s.estimated)]));
    const figures = (e, scale) => (e ? [fmt(e.rmse * scale), fmt(e.r2), pct(e.integral_relative_error)] : ['–', '–', '–']);
    el.append(h('h3', {}, 'Error figures (estimate and quasi-static against the measurement, every sample)'),
      h('div', { class: 'scroll' }, h('table', { id: 'vsensor-errors' },
        h('thead', {},
          h('tr', {}, h('th', { rowspan: 2 }, 'signal'), h('th', { rowspan: 2 }, 'unit'),
            h('th', { colspan: 3, class: 'num' }, 'estimate'), h('th', { colspan: 3, class: 'num' }, 'quasi-static')),
          h('tr', {}, ['RMSE', 'R²', 'integral error', 'RMSE', 'R²', 'integral error'].map((c) => h('th', { class: 'num' }, c)))),
        h('tbody', {}, result.signals.map((s) => {
          const u = units.get(s.name);
          return h('tr', { 'data-signal': s.name }, h('td', {}, s.name), h('td', {}, u.unit),
            [...figures(s.error, u.scale), ...figures(s.quasi_static_error, u.scale)].map((v) => h('td', { class: 'num' }, v)));
        })))),
      h('p', { class: 'small muted' }, 'Integral error: (∫ estimate − ∫ measured) / |∫ measured| over the transient. – : the dataset has no measurement of the signal (or the signal has no quasi-static estimate).'));
    el.append(h('h3', {}, 'Measured, estimated and quasi-static (as Fig. 6.6-6.12)'));
    const grid = h('div', { class: 'grid2' });
    el.append(grid);
    const sync = 'vsensor-' + Math.random().toString(36).slice(2);
    for (const s of result.signals) {
      const u = units.get(s.name);
      const scaled = (v) => v.map((x) => (x === null || !Number.isFinite(x) ? null : x * u.scale));
      const series = [];
      if (s.measured) series.push({ label: 'measured', values: scaled(s.measured), color: '#5b6475' });
      series.push({ label: 'estimated', values: scaled(s.estimated), color: '#1f6feb' });
      if (s.quasi_static) series.push({ label: 'quasi-static', values: scaled(s.quasi_static), color: '#d97706', dash: [6, 4] });
      const box = h('div', { class: 'plot', 'data-plot': 'vsensor', 'data-signal': s.name });
      grid.append(h('div', {}, h('h4', {}, `${s.name} [${u.unit}]`), box));
      lineChart(box, { x: t, series, xLabel: 't [s]', yLabel: u.unit, height: 220, sync });
    }
  },
};
