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
