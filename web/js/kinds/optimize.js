// optimize: optimal actuator trajectories of a load transient by direct single shooting on the
// engine model, coarse to fine (thesis 7.3). Result: reference against optimized trajectories,
// the totals table (Tables 7.5-7.7) and the solver statistics.

import { h, fmt, producedButtons } from '../dom.js';
import { download } from '../api.js';
import { lineChart } from '../plot.js';
import { timePanels } from '../trajectories.js';
import { modelsOf } from '../models.js';

/** The optimised inputs each case takes by default (the job's `default_inputs`). */
const CASE_INPUTS = {
  load_step: ['u_vtg', 'u_egr'],
  load_drop: ['u_vtg', 'u_egr', 'u_thr'],
  driveability: ['u_vtg', 'u_egr', 't_l'],
};
/** The optimisation window [s] each case takes by default. */
const CASE_WINDOW = { load_step: [0.3, 2.3], load_drop: [0.3, 1.5], driveability: [0.3, 1.8] };

/** Panels of the optimize result's series (units of the worker's `Series`). */
const PANELS = [
  { id: 'actuators', title: 'Actuators u_vtg, u_egr, u_thr', unit: '-', columns: [['u_vtg', 1], ['u_egr', 1], ['u_thr', 1]] },
  { id: 'u_soi', title: 'Start of injection u_soi', unit: '°CA aTDC', columns: [['u_soi', 1]] },
  { id: 'p_f', title: 'Rail pressure set point p_f,des', unit: 'bar', columns: [['p_f_des', 1e-5]] },
  { id: 'p_2', title: 'Boost pressure p_2', unit: 'bar', columns: [['p_2', 1e-5]] },
  { id: 'egr_rate', title: 'EGR rate', unit: '%', columns: [['egr_rate', 100]] },
  { id: 'lambda', title: 'Air-to-fuel ratio λ', unit: '-', columns: [['lambda', 1]] },
  { id: 't_e', title: 'Torque t_e and load torque t_l', unit: 'N m', columns: [['torque', 1], ['t_l', 1]] },
  { id: 'm_f', title: 'Fuel mass flow m_f', unit: 'g/s', columns: [['m_f', 1]] },
  { id: 'nox', title: 'NOx mass flow', unit: 'mg/s', columns: [['nox', 1e3]] },
  { id: 'pm', title: 'PM mass flow', unit: 'mg/s', columns: [['pm', 1]] },
];

const TERMINATION = {
  max_iterations: 'iteration budget used up',
  projected_gradient: 'converged (projected gradient below tolerance)',
  small_progress: 'converged (an iteration improved the cost by less than the tolerance)',
  line_search_failed: 'no descent step found (finite-difference noise at the optimum)',
  non_finite_start: 'the cost at the start is not finite',
};

const QUANTITIES = [['m_f', 'Fuel m_f', 'g'], ['m_nox', 'NOx m_NOx', 'g'], ['m_pm', 'PM m_PM', 'mg'], ['e_mech', 'Work E_mech', 'kJ']];

const pct = (x) => (Number.isFinite(x) ? `${x.toFixed(1)} %` : '–');

export default {
  kind: 'optimize',
  title: 'Optimal control of a transient',
  summary: 'Finds the actuator trajectories that minimise the cost of a load transient of the engine model by direct single shooting: the chosen inputs are piecewise constant on a time grid inside the window, the others follow the reference run of the baseline ECU, and the solution on a coarse grid starts the next finer one (thesis 7.3). The result compares reference and optimized runs (Fig. 7.8-7.17, Tables 7.5-7.7).',
  datasets: { help: 'None: the engine is simulated.' },
  metric: ['cost'],
  metricX: 'report',
  layout: ['engine', 'case', 'inputs', 'window', 'tail', 'grid', 'grids', 'cost_type', 'w', 'w1', 'w2', 'max_iterations', 'emission_model'],
  fields: {
    engine: { type: 'enum', options: ['light_duty', 'heavy_duty'], help: 'Built-in engine. The built-in cases run at 2250 and 2750 rpm: the heavy-duty engine (600-2500 rpm) takes the load step only.' },
    case: { options: [
      { value: 'load_step', label: 'load_step — case 1: 20 → 80 % load at 2250 rpm, cost (7.59)' },
      { value: 'load_drop', label: 'load_drop — case 2: 80 → 20 % load at 2750 rpm, throttle included' },
      { value: 'driveability', label: 'driveability — case 3: load step with the driveability cost (7.62)' },
    ], help: 'The transient of thesis 7.3.4 (4 s simulated, the load changes at 0.5 s; load in % of the rated torque). Changing it resets the inputs and the window to the case\u2019s.' },
    inputs: { type: 'set', required: true, options: [
      { value: 'u_vtg', label: 'u_vtg (VTG position)' }, { value: 'u_egr', label: 'u_egr (EGR valve)' },
      { value: 'u_thr', label: 'u_thr (throttle)' }, { value: 'p_f', label: 'p_f (rail pressure set point p_f,des)' },
      { value: 'u_soi', label: 'u_soi (start of injection)' }, { value: 't_l', label: 't_l (load torque; driveability cost only)' },
    ], default: CASE_INPUTS.load_step, help: 'The inputs optimised (bounds of Table 7.3); the others follow the reference run. Each adds one parameter per grid segment.' },
    window: { help: 'Optimisation window t0, t1 [s] inside the 4 s horizon. Empty: the case\u2019s (0.3, 2.3 for the load step; 0.3, 1.5 for the load drop; 0.3, 1.8 for driveability).' },
    grids: { placeholder: 'the default refinement', help: 'Coarse-to-fine steps [s], decreasing, ending with the grid, e.g. 0.4, 0.2, 0.1. Empty: the default refinement (the window in 5, 10, 20 segments for a 0.1 s grid on 2 s).' },
    emission_model: { type: 'enum',
      options: ({ models }) => [{ value: 'ground_truth', label: 'ground_truth (the engine model\u2019s own NOx and PM)' },
        ...modelsOf(models, 'emission').map((m) => ({ value: m.id, label: `${m.name} (${m.id})` }))],
      help: 'Emissions in the cost: the virtual engine\u2019s, or a fitted raw emission model (see Models), if the server supports it.' },
    // The cost and the path constraints are the form-only fields below (toParams).
    cost: { hidden: true },
    constraints: { hidden: true },
  },
  local: [
    { name: 'cost_type', label: 'cost', type: 'enum', field: 'params.cost', options: [
      { value: '', label: 'the case\u2019s (emissions, w = 10; driveability, w1 = 40, w2 = 0.9)' },
      { value: 'emissions', label: 'emissions (7.59): fuel + w · NOx' },
      { value: 'driveability', label: 'driveability (7.62): torque tracking and emissions' },
    ], default: '', help: 'The cost function. Its weights are the next fields.' },
    { name: 'w', type: 'number', default: 10, field: 'params.cost.w', help: 'NOx weight w of the emissions cost (7.59); Table 7.4 gives it per emission standard and vehicle.' },
    { name: 'w1', type: 'number', default: 40, field: 'params.cost.w1', help: 'Weight w1 of the driveability cost (7.62).' },
    { name: 'w2', type: 'number', default: 0.9, field: 'params.cost.w2', help: 'Weight w2 of the driveability cost (7.62).' },
    { name: 'lambda_min', group: 'Path constraints (off by default)', type: 'number', default: null, placeholder: 'off', field: 'params.constraints.lambda_min', help: 'Path constraint: minimum air/fuel ratio λ (smoke limit), 1 to 5. Empty: off.' },
    { name: 'p_exh_max', group: 'Path constraints (off by default)', type: 'number', default: null, placeholder: 'off', field: 'params.constraints.p_exh_max', help: 'Path constraint: maximum exhaust manifold pressure [bar], 1.1 to 10. Empty: off.' },
    { name: 'omega_tc_max', group: 'Path constraints (off by default)', type: 'number', default: null, placeholder: 'off', field: 'params.constraints.omega_tc_max', help: 'Path constraint: maximum turbocharger speed [rad/s]. Empty: off.' },
    { name: 'surge_margin_min', group: 'Path constraints (off by default)', type: 'number', default: null, placeholder: 'off', field: 'params.constraints.surge_margin_min', help: 'Path constraint: minimum compressor surge margin [-], -1 to 1. Empty: off.' },
    { name: 'constraint_weight', group: 'Path constraints (off by default)', label: 'constraint weight', type: 'number', default: 1e4, field: 'params.constraints.weight', help: 'Penalty weight ρ of the path constraints (per second of violation of relative size 1).' },
  ],
  /** Resets the inputs and the window hint to the case's defaults when the case changes. */
  wire(inputs) {
    const caseSel = inputs.get('case');
    const window = inputs.get('window');
    const sync = () => {
      const wanted = CASE_INPUTS[caseSel.value] || [];
      for (const c of inputs.get('inputs').querySelectorAll('input')) c.checked = wanted.includes(c.value);
      window.placeholder = `the case's: ${(CASE_WINDOW[caseSel.value] || []).join(', ')}`;
    };
    caseSel.addEventListener('change', sync);
    sync();
  },
  toParams({ cost_type, w, w1, w2, lambda_min, p_exh_max, omega_tc_max, surge_margin_min, constraint_weight, ...rest }) {
    const params = { ...rest };
    if (cost_type === 'emissions') params.cost = { type: 'emissions', w };
    else if (cost_type === 'driveability') params.cost = { type: 'driveability', w1, w2 };
    const constraints = { lambda_min, p_exh_max: p_exh_max === null ? null : p_exh_max * 1e5, omega_tc_max, surge_margin_min };
    const active = Object.fromEntries(Object.entries(constraints).filter(([, v]) => v !== null));
    if (Object.keys(active).length || constraint_weight !== 1e4) params.constraints = { ...active, weight: constraint_weight };
    return params;
  },
  render(result, el) {
    const cost = result.cost_function;
    const costText = cost.type === 'driveability' ? `driveability (7.62), w1 = ${fmt(cost.w1)}, w2 = ${fmt(cost.w2)}` : `emissions (7.59), w = ${fmt(cost.w)}`;
    const change = (100 * (result.optimized_cost - result.reference_cost)) / Math.abs(result.reference_cost);
    el.append(h('p', {}, `${result.engine}, case ${result.case}: optimised ${result.inputs.join(', ')} with the ${costText}. `,
      'Cost ', h('strong', {}, fmt(result.reference_cost)), ' (reference) → ', h('strong', { id: 'optimize-cost' }, fmt(result.optimized_cost)),
      ` (optimized, ${Number.isFinite(change) ? (change > 0 ? '+' : '') + change.toFixed(1) : '–'} %).`));

    el.append(producedButtons(result, download));
    // The window's totals (what the cost integrates, as Tables 7.5-7.7) beside the whole
    // horizon's (what the window's inputs leave behind after it) and, with a fitted model, the
    // virtual engine's own emissions over the window.
    const totalsTable = (id, rows) => h('div', { class: 'scroll' }, h('table', { id },
      h('thead', {}, h('tr', {}, h('th', {}, 'run'), QUANTITIES.map(([, label, unit]) => h('th', { class: 'num' }, `${label} [${unit}]`)))),
      h('tbody', {}, rows.map((row, i) => h('tr', {}, h('td', {}, i === 0 ? 'reference' : `optimized (${row.label})`),
        QUANTITIES.map(([key]) => h('td', { class: 'num' }, fmt(row.totals[key]), ' ', h('span', { class: 'muted' }, `(${pct(row.percent[key])})`))))))));
    const [t0, t1] = [result.grid.t0, result.grid.t1];
    const horizon = result.reference.t.length ? result.reference.t[result.reference.t.length - 1] : null;
    const scopes = [[`Window ${fmt(t0)}-${fmt(t1)} s`, 'optimize-totals', result.totals],
      [`Horizon 0-${fmt(horizon)} s`, 'optimize-totals-horizon', result.totals_horizon],
      [`Ground truth, window ${fmt(t0)}-${fmt(t1)} s`, 'optimize-totals-ground-truth', result.totals_ground_truth]].filter(([, , rows]) => rows && rows.length);
    el.append(h('h3', {}, 'Totals (as Tables 7.5-7.7)'),
      h('div', { class: 'side-by-side', id: 'optimize-totals-scopes' }, scopes.map(([title, id, rows]) => h('div', { class: 'scope' }, h('h4', {}, title), totalsTable(id, rows)))),
      h('p', { class: 'small muted' }, 'In brackets: the percentage of the reference run. The window is what the cost integrates (with the tail after it, on which the inputs return to the reference); the horizon shows what the window\u2019s inputs leave behind after it; the ground truth, with a fitted emission model, the virtual engine\u2019s own emissions. E_mech matters for the driveability case, whose load torque is optimised.'));

    el.append(h('h3', {}, 'Trajectories: reference (solid) and optimized (dashed) (as Fig. 7.8-7.17)'));
    timePanels(el, [{ label: 'reference', t: result.reference.t, series: result.reference },
      { label: 'optimized', t: result.optimized.t, series: result.optimized }], { panels: PANELS });

    el.append(h('h3', {}, 'Solver'));
    el.append(h('dl', { class: 'kv', id: 'optimize-stats' },
      h('dt', {}, 'iterations'), h('dd', {}, result.iterations),
      h('dt', {}, 'cost evaluations'), h('dd', {}, result.evaluations),
      h('dt', {}, 'termination (final grid)'), h('dd', {}, TERMINATION[result.termination] || result.termination),
      h('dt', {}, 'final grid'), h('dd', {}, `${result.grid.segments} segments on [${fmt(result.grid.t0)}, ${fmt(result.grid.t1)}] s, ${result.q.length} parameters`)));
    const stages = result.stages || [];
    el.append(h('div', { class: 'scroll' }, h('table', { id: 'optimize-stages' },
      h('thead', {}, h('tr', {}, h('th', {}, 'grid'), ['step [s]', 'segments', 'iterations', 'evaluations', 'start cost', 'cost'].map((c) => h('th', { class: 'num' }, c)), h('th', {}, 'termination'))),
      h('tbody', {}, stages.map((s, i) => h('tr', {}, h('td', {}, i + 1), h('td', { class: 'num' }, fmt((s.grid.t1 - s.grid.t0) / s.grid.segments)),
        h('td', { class: 'num' }, s.grid.segments), h('td', { class: 'num' }, s.result.iterations), h('td', { class: 'num' }, s.result.evaluations),
        h('td', { class: 'num' }, fmt(s.result.start_cost)), h('td', { class: 'num' }, fmt(s.result.cost)), h('td', {}, s.result.termination)))))));
    // The cost history, the grids one after another (each starts from the previous optimum).
    const x = [], series = stages.map(() => []);
    stages.forEach((s, i) => s.result.history.forEach((rec) => {
      x.push(x.length);
      series.forEach((vals, j) => vals.push(j === i ? rec.cost : null));
    }));
    if (x.length > 1) {
      // A log scale when the costs span more than a decade (e.g. a start far outside a fitted
      // model's range) and all are positive, so the later iterations are not a flat line.
      const costs = series.flat().filter((v) => v !== null);
      const logY = costs.every((v) => v > 0) && Math.max(...costs) > 10 * Math.min(...costs);
      const p = h('div', { class: 'plot', 'data-plot': 'optimize-history', 'data-scale': logY ? 'log' : 'linear' });
      el.append(h('h4', {}, `Cost per iteration, grid after grid${logY ? ' (log scale)' : ''}`), p);
      lineChart(p, { x, xLabel: 'iteration (all grids)', yLabel: 'cost', points: true, integerX: true, logY,
        series: stages.map((s, i) => ({ label: `grid ${i + 1} (${s.grid.segments} segments)`, values: series[i] })) });
    }
  },
};
