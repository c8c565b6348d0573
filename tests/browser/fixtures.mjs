// Results in the shapes of the ivs and sr kinds (worker/src/ivs, worker/src/sr on their
// branches: IvsResult, SrResult as serde serialises them), for the views of kinds this
// branch's server cannot run yet. Values are made up; only the shapes matter.

const score = (dataset, mse, r2) => ({ dataset, validation_mse: mse, validation_mse_units: mse * 4e-6, r2 });
const entry = (inputs, mse) => ({
  inputs, fitness: mse * (1 + Math.max(0, inputs.length - 3) * 0.1), mse_sum: mse,
  datasets: [score('ds_a', mse * 0.6, 1 - mse), score('ds_b', mse * 0.4, 1 - mse * 0.8)],
});

export const ivsResult = {
  target: 'gamma_nox',
  always_in: ['c_m', 'p_mf'],
  candidates: ['gamma_p_2', 'gamma_u_soi', 'gamma_x_egr', 'gamma_t_im', 'gamma_p_rail'],
  settings: { n_desired: 3, population: 40, generations: 12, hidden_neurons: 5, restarts: 3, train_fraction: 0.7,
    split_column: null, mutation: 'point', elite: 4, crossover: 10, mutants: 26, r01: 0.1, r10: 0.5,
    max_epochs: 200, max_fail: 6, top_k: 3 },
  datasets: [
    { dataset: 'ds_a', train_rows: 140, validation_rows: 60, target_mean: 1.02, target_std: 0.21 },
    { dataset: 'ds_b', train_rows: 98, validation_rows: 42, target_mean: 0.97, target_std: 0.18 },
  ],
  best: entry(['gamma_u_soi', 'gamma_x_egr', 'gamma_p_2'], 0.05),
  front: [
    { size: 0, entries: [entry([], 0.9)] },
    { size: 1, entries: [entry(['gamma_x_egr'], 0.4), entry(['gamma_u_soi'], 0.55)] },
    { size: 2, entries: [entry(['gamma_u_soi', 'gamma_x_egr'], 0.12), entry(['gamma_x_egr', 'gamma_p_2'], 0.2)] },
    { size: 3, entries: [entry(['gamma_u_soi', 'gamma_x_egr', 'gamma_p_2'], 0.05)] },
    { size: 4, entries: [entry(['gamma_u_soi', 'gamma_x_egr', 'gamma_p_2', 'gamma_t_im'], 0.048)] },
  ],
  cost_front: null,
  history: Array.from({ length: 12 }, (_, g) => ({ generation: g, best: 0.3 / (g + 1) + 0.05, mean: 0.6 / (g + 1) + 0.1,
    distinct: 40 - g, networks: 240 * (g + 1), cache_hits: 30 * g })),
  networks_trained: 2880, cache_hits: 1980, unique_subsets: 31,
};

const line = (n, f) => Array.from({ length: n }, (_, i) => f(i));
const fit = (id, name, a) => ({
  dataset_id: id, name, parameters: { c0: a, c1: 0.8 * a, c2: -0.3 },
  train: { rows: 70, mse: 1e-3, rmse: 0.0316, mae: 0.025, r2: 0.97 },
  validation: { rows: 30, mse: 1.4e-3, rmse: 0.0374, mae: 0.03, r2: 0.95 },
  train_points: { measured: line(70, (i) => 0.5 + i / 70), predicted: line(70, (i) => 0.5 + i / 70 + 0.03 * Math.sin(i)) },
  validation_points: { measured: line(30, (i) => 0.55 + i / 30), predicted: line(30, (i) => 0.55 + i / 30 + 0.04 * Math.cos(i)) },
});

export const srResult = {
  formula: { text: 'c0 * exp(c1 * gamma_x_egr) * gamma_u_soi ^ c2', latex: 'c_0 e^{c_1 \\gamma_{x_{egr}}} \\gamma_{u_{soi}}^{c_2}',
    sympy: 'c0*exp(c1*gamma_x_egr)*gamma_u_soi**c2', nodes: 9, variables: ['gamma_x_egr', 'gamma_u_soi'], parameters: ['c0', 'c1', 'c2'] },
  datasets: [fit('ds_a', 'light duty', 1.1), fit('ds_b', 'heavy duty', 0.9)],
  train_fitness: 2e-3, validation_fitness: 2.8e-3,
  pareto_front: [
    { nodes: 3, text: 'c0 * gamma_x_egr', train_fitness: 0.02, validation_fitness: 0.024, parameters: [{ c0: 1 }, { c0: 0.9 }] },
    { nodes: 5, text: 'c0 * exp(c1 * gamma_x_egr)', train_fitness: 0.006, validation_fitness: 0.008, parameters: [{}, {}] },
    { nodes: 9, text: 'c0 * exp(c1 * gamma_x_egr) * gamma_u_soi ^ c2', train_fitness: 0.002, validation_fitness: 0.0028, parameters: [{}, {}] },
  ],
  history: line(20, (g) => ({ generation: g, best: 0.02 / (g + 1), mean: 0.1 / (g + 1) })),
  stop: null, train_fraction_sweep: [],
  counts: { generations: 20, trees_evaluated: 20000, duplicates_reused: 3000, local_search_calls: 17000,
    local_search_evaluations: 170000, node_evaluations: 1e8, elapsed_s: 12.5, rows_dropped: [0, 0] },
  settings: {}, local_search_iterations: 20,
};
