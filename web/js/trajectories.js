// Time-series panels on one shared time axis (thesis Fig. 7.8-7.17) and the totals table
// (Tables 7.5-7.7), shared by the simulate and optimize views.

import { h, fmt } from './dom.js';
import { lineChart } from './plot.js';

/**
 * The panels drawn for a run: each a title, a unit, and series given as (column, scale, label).
 * Columns missing from a run are left out; a panel with none is skipped.
 */
export const PANELS = [
  { id: 'actuators', title: 'Actuators u_vtg, u_egr, u_thr', unit: '-', columns: [['u_vtg', 1], ['u_egr', 1], ['u_thr', 1]] },
  { id: 'u_soi', title: 'Start of injection u_soi', unit: '°CA aTDC', columns: [['u_soi', 1]] },
  { id: 'm_f', title: 'Fuel mass flow m_f', unit: 'g/s', columns: [['m_f', 1e3]] },
  { id: 'p_2', title: 'Boost pressure p_2', unit: 'bar', columns: [['p_2', 1e-5]] },
  { id: 'egr_rate', title: 'EGR rate', unit: '%', columns: [['egr_rate', 100]] },
  { id: 'lambda', title: 'Air-to-fuel ratio λ', unit: '-', columns: [['lambda', 1]] },
  { id: 't_e', title: 'Brake torque t_e', unit: 'N m', columns: [['t_e', 1]] },
  { id: 'nox', title: 'NOx mass flow', unit: 'mg/s', columns: [['nox', 1e6]] },
  { id: 'pm', title: 'PM mass flow', unit: 'mg/s', columns: [['m_pm', 1e6]] },
  { id: 'n_e', title: 'Engine speed n_e', unit: 'rpm', columns: [['n_e', 1]] },
];

/**
 * Draws the panels for runs = [{label, t, series}] (one run: its columns; several: each column
 * once per run, later runs dashed), every chart on the time axis of the first run, cursors synced.
 * `panels` defaults to PANELS (the simulate result's columns and units).
 */
export function timePanels(el, runs, { sync = 'time-' + Math.random().toString(36).slice(2), panels = PANELS } = {}) {
  const grid = h('div', { class: 'grid2' });
  el.append(grid);
  const colors = ['#1f6feb', '#d97706', '#16a34a'];
  for (const panel of panels) {
    const series = [];
    panel.columns.forEach(([column, scale], c) => {
      runs.forEach((run, r) => {
        const values = run.series[column];
        if (!values) return;
        const label = runs.length > 1 ? `${column} ${run.label}` : column;
        series.push({ label, values: values.map((v) => (v === null ? null : v * scale)),
          color: colors[(panel.columns.length > 1 ? c : r) % colors.length], dash: r > 0 ? [6, 4] : undefined });
      });
    });
    if (!series.length) continue;
    const box = h('div', { class: 'plot', 'data-plot': 'trajectory', 'data-panel': panel.id });
    grid.append(h('div', {}, h('h4', {}, `${panel.title} [${panel.unit}]`), box));
    lineChart(box, { x: runs[0].t, series, xLabel: 't [s]', yLabel: panel.unit, height: 220, sync });
  }
}

/** The totals rows: [label, unit, value of totals]; the specific figures per kWh of work. */
const TOTALS = [
  ['Fuel', 'g', (s) => s.m_f],
  ['NOx', 'g', (s) => s.m_nox],
  ['PM', 'mg', (s) => s.m_pm],
  ['Mechanical work', 'kJ', (s) => s.e_mech],
  ['Specific NOx', 'g/kWh', (s) => (s.e_mech > 0 ? s.m_nox / (s.e_mech / 3600) : null)],
  ['Specific PM', 'mg/kWh', (s) => (s.e_mech > 0 ? s.m_pm / (s.e_mech / 3600) : null)],
  ['Specific fuel', 'g/kWh', (s) => (s.e_mech > 0 ? s.m_f / (s.e_mech / 3600) : null)],
];

/**
 * The totals table: columns = [{label, totals}] (totals with m_f [g], m_nox [g], m_pm [mg],
 * e_mech [kJ]); with two columns a third gives the change of the second against the first in %.
 */
export function totalsTable(columns, { id = 'totals' } = {}) {
  const change = columns.length === 2;
  const pct = (a, b) => (a === null || b === null || !a ? null : (100 * (b - a)) / Math.abs(a));
  return h('div', { class: 'scroll' }, h('table', { id },
    h('thead', {}, h('tr', {}, h('th', {}, 'quantity'), h('th', {}, 'unit'), columns.map((c) => h('th', { class: 'num' }, c.label)),
      change ? h('th', { class: 'num' }, 'change [%]') : null)),
    h('tbody', {}, TOTALS.map(([label, unit, get]) => {
      const values = columns.map((c) => get(c.totals));
      const d = change ? pct(values[0], values[1]) : null;
      return h('tr', {}, h('td', {}, label), h('td', {}, unit), values.map((v) => h('td', { class: 'num' }, fmt(v))),
        change ? h('td', { class: 'num' }, d === null ? '–' : (d > 0 ? '+' : '') + d.toFixed(1)) : null);
    }))));
}
