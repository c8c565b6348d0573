// Models (REST /api/v1/models): one resource type for raw emission models (NOx, PM; thesis 5.8,
// 5.13) and combustion models (phi_b50, phi_b90; thesis 6.5-6.10), told apart by their outputs.

/** The outputs a model can have, with their labels and what the sr job must model. */
export const OUTPUTS = [
  { name: 'nox', label: 'NOx', target: 'gamma_nox' },
  { name: 'pm', label: 'PM', target: 'gamma_pm' },
  { name: 'phi_b50', label: 'φ_B50', target: 'gamma_dphi_soi_b50' },
  { name: 'phi_b90', label: 'φ_B90', target: 'gamma_dphi_soi_b90' },
];

/**
 * Models by what they predict (`sources.outputs` of a listed model): `emission` models have a
 * NOx or PM output, `combustion` models phi_b50 / phi_b90. Models stored before outputs were
 * listed are emission models.
 */
export const modelsOf = (models, kind) => models.filter((m) => {
  const outputs = m.sources?.outputs || ['nox'];
  const wanted = kind === 'combustion' ? ['phi_b50', 'phi_b90'] : ['nox', 'pm'];
  return outputs.some((o) => wanted.includes(o));
});

/**
 * Succeeded sr jobs (in the order given) with what each models, read from its result's
 * settings: `target` and `inputs` (null and [] when the result cannot be read).
 */
export const srJobsWithTargets = (api, srJobs) => Promise.all(srJobs.map(async (j) => {
  try {
    const { settings } = await api(`/jobs/${j.id}/result`);
    return { ...j, target: settings?.target ?? null, inputs: settings?.inputs || [] };
  } catch {
    return { ...j, target: null, inputs: [] };
  }
}));

/** An sr job's label in a model's picker: its target and inputs. */
export const srJobLabel = (j) => `${j.id}: ${j.target ?? '?'} from ${j.inputs.join(', ') || '?'}`;

/** The sr job to preselect for an output: the first (newest) whose target is the output's. */
export const srJobFor = (output, srJobs) => srJobs.find((j) => j.target === output.target);

/** The model as a standalone C99 function (GET /models/{id}/code), for the models table. */
export const codeButton = (m, download, downloadButton) => downloadButton('C code',
  `/models/${encodeURIComponent(m.id)}/code`, `${m.id}.c`, download);

const num = (x) => (typeof x === 'number' && Number.isFinite(x) ? Number(x.toPrecision(3)).toString() : '–');
const range = (r) => `[${num(r[0])}, ${num(r[1])}]`;
const stats = (label, s) => (s ? `${label} R² ${num(s.r2)}, RMSE ${num(s.rmse)} (${s.rows} rows)` : null);

/**
 * What a model's `validity` says, as lines of text for the models page: the base-map region
 * (c_m [m/s], p_mf [Pa] ranges and its hull's vertices) and per output its formula inputs'
 * training ranges and the fit quality of the correction factor on the sr job's rows
 * (training rows: fitted on; validation: selection only; test: held out), with the engine.
 * Models stored before this was recorded show "not recorded".
 */
export const validityLines = (m) => {
  const v = m.validity;
  if (!v) return ['validity not recorded'];
  const r = v.region;
  const lines = [`base maps: c_m ${range(r.c_m)} m/s, p_mf ${range(r.p_mf)} Pa (${r.points} points, hull of ${r.boundary.length})`];
  for (const o of OUTPUTS) {
    const out = v.outputs?.[o.name];
    if (!out) continue;
    const inputs = Object.entries(out.inputs || {}).map(([k, b]) => `${k} ${range(b)}`).join(', ');
    lines.push(`${o.label} inputs: ${inputs || 'ranges not recorded'}`);
    const q = out.quality;
    if (!q) { lines.push(`${o.label} quality: not recorded`); continue; }
    const figures = [stats('train', q.train), stats('validation', q.validation), stats('test (held out)', q.test)].filter(Boolean);
    lines.push(`${o.label} quality of ${q.target} on ${q.engine || q.dataset_name}: ${figures.join('; ')}`);
  }
  return lines;
};
