//! What a job will cost before it runs: CPU time and peak memory estimated from its parameters
//! and its datasets' row counts, so a service can refuse a job that would take the machine.
//!
//! The estimates are deliberately optimistic about speed (each rate is a few times faster than
//! the benches measure) and count memory by the method's largest live structures: a job is
//! refused only when it would exceed a limit even on a fast machine. Each estimate names the
//! parameter that drives it, so the refusal can say what to change.

use crate::job::{JobParams, JobSpec};

/// A job's estimated cost.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// CPU time on one core [s]; divide by the threads for the wall time of parallel methods.
    pub core_seconds: f64,
    /// Peak memory of the job's own data [bytes] (datasets already loaded excluded).
    pub peak_bytes: f64,
    /// The parameter that drives the time (a field path such as `params.generations`).
    pub time_driver: &'static str,
    /// The parameter that drives the memory.
    pub memory_driver: &'static str,
}

/// Expression-tree node evaluations per second and core (the sr bench measures 5e8 on the
/// 300-row trees of its interpreter test; 2e9 is the optimistic bound).
const SR_NODE_EVALS_PER_S: f64 = 2e9;
/// Bytes per tree node held by the search: the node (16 B), its copy in the offspring and in
/// the duplicate-detection key (8 B), and the hall of fame.
const SR_BYTES_PER_NODE: f64 = 48.0;
/// Network trainings per second and core at the thesis's scale (ivs bench: about 250 per core
/// on 300 rows with 5 hidden neurons; 1,000 is the optimistic bound).
const IVS_NETWORKS_PER_S: f64 = 1_000.0;
/// Engine-model steps per second and core (the mvem bench: 1,213x real time at h = 2 ms,
/// i.e. 6e5 steps/s; 2e6 is the optimistic bound).
const MVEM_STEPS_PER_S: f64 = 2e6;
/// The engine model's fixed step [s] (linearly implicit Euler, `mvem`).
const MVEM_STEP_S: f64 = 2e-3;
/// Memory of one number of a result series: the f64, its JSON text and the parsed JSON value
/// while the result is stored.
const RESULT_BYTES_PER_VALUE: f64 = 80.0;
/// Series in a simulate or optimize result (states, actuators, emissions).
const RESULT_SERIES: f64 = 40.0;

impl Estimate {
    fn small() -> Estimate {
        Estimate {
            core_seconds: 1.0,
            peak_bytes: 64e6,
            time_driver: "params",
            memory_driver: "params",
        }
    }
}

/// The estimate of `spec` with its datasets of `rows` rows each.
pub fn estimate(spec: &JobSpec, rows: &[usize]) -> Estimate {
    let total_rows = rows.iter().sum::<usize>().max(1) as f64;
    match &spec.params {
        JobParams::Sr(p) => {
            let population = p.population as f64;
            let generations = p.generations as f64 + 1.0;
            let mean_nodes = (p.max_nodes as f64 / 2.0).max(1.0);
            let search_rows = p
                .search_rows
                .map_or(total_rows, |r| (r * rows.len().max(1)) as f64)
                .min(total_rows);
            let lm = p.iterations() as f64;
            // Each LM iteration: a forward pass and a reverse pass per parameter block.
            let per_tree = search_rows * mean_nodes * (1.0 + lm * 2.0);
            let trees = if p.formula.is_some() {
                1.0
            } else {
                population * generations
            };
            Estimate {
                core_seconds: trees * per_tree / SR_NODE_EVALS_PER_S,
                peak_bytes: population * p.max_nodes as f64 * SR_BYTES_PER_NODE
                    + total_rows * p.max_nodes as f64 * 8.0 * 2.0,
                time_driver: "params.generations",
                memory_driver: "params.population",
            }
        }
        JobParams::Ivs(p) => {
            let networks = (p.population * p.generations * p.restarts.max(1)) as f64;
            let inputs = p.n_desired as f64 + 1.0;
            let weights = (inputs + 1.0) * p.hidden_neurons as f64 + p.hidden_neurons as f64 + 1.0;
            // LM cost grows with rows x weights^2 (the Jacobian's normal matrix); the rate is
            // for 600 rows and 26 weights.
            let scale = (total_rows / 600.0) * (weights / 26.0).powi(2);
            Estimate {
                core_seconds: networks * scale / IVS_NETWORKS_PER_S,
                peak_bytes: 64e6 + total_rows * weights * 8.0 * 4.0,
                time_driver: "params.generations",
                memory_driver: "params.population",
            }
        }
        JobParams::Simulate(p) => {
            let steps = p.duration / MVEM_STEP_S;
            let samples = p.duration * p.output_rate;
            Estimate {
                core_seconds: steps / MVEM_STEPS_PER_S,
                peak_bytes: samples * RESULT_SERIES * RESULT_BYTES_PER_VALUE,
                time_driver: "params.duration",
                memory_driver: "params.output_rate",
            }
        }
        JobParams::Optimize(p) => match p.resolve() {
            Ok(o) => {
                let horizon = o.transient.duration;
                let steps = horizon / MVEM_STEP_S;
                // Each grid: max_iterations quasi-Newton steps, each a gradient (one run per
                // parameter, by finite differences) and a few line-search runs.
                let runs: f64 = o
                    .grids
                    .iter()
                    .map(|g| {
                        let n = (g.segments * o.inputs.len()) as f64;
                        o.max_iterations as f64 * (n + 4.0)
                    })
                    .sum();
                let samples = horizon / MVEM_STEP_S;
                Estimate {
                    core_seconds: runs * steps / MVEM_STEPS_PER_S,
                    peak_bytes: 64e6 + samples * RESULT_SERIES * RESULT_BYTES_PER_VALUE * 2.0,
                    time_driver: "params.max_iterations",
                    memory_driver: "params.grid",
                }
            }
            Err(_) => Estimate::small(),
        },
        JobParams::Qss(_) | JobParams::Vsensor(_) => Estimate {
            core_seconds: total_rows * 1e-5,
            peak_bytes: 64e6 + total_rows * RESULT_SERIES * RESULT_BYTES_PER_VALUE,
            time_driver: "datasets",
            memory_driver: "datasets",
        },
        JobParams::Testbench(_) => Estimate::small(),
        // It sleeps: no CPU time, whatever its wall time.
        #[cfg(feature = "test-jobs")]
        JobParams::Spin(_) => Estimate {
            core_seconds: 0.0,
            ..Estimate::small()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::JobKind;
    use crate::sr::SrParams;

    fn sr(f: impl Fn(&mut SrParams)) -> JobSpec {
        let mut p = SrParams::new("y", &["x"]);
        f(&mut p);
        JobSpec {
            kind: JobKind::Sr,
            datasets: vec!["a".into()],
            params: JobParams::Sr(Box::new(p)),
            seed: 1,
        }
    }

    /// The thesis-scale search (1,000 trees x 100 generations on 2 x 300 rows, measured 34 s
    /// on 2 cores) is estimated below its measured time, and the hostile cases of the
    /// hardening issue far above any sane limit.
    #[test]
    fn thesis_scale_is_cheap_and_hostile_sizes_are_not() {
        let thesis = estimate(
            &sr(|p| {
                p.population = 1000;
                p.generations = 100;
            }),
            &[300, 300],
        );
        assert!(thesis.core_seconds < 68.0, "{thesis:?}");
        assert!(thesis.peak_bytes < 100e6, "{thesis:?}");
        let wide = estimate(
            &sr(|p| {
                p.population = 1_000_000;
                p.max_nodes = 255;
            }),
            &[300],
        );
        assert!(wide.peak_bytes > 10e9, "{wide:?}");
        assert_eq!(wide.memory_driver, "params.population");
        let long = estimate(&sr(|p| p.generations = 1_000_000), &[300]);
        assert!(long.core_seconds > 8.0 * 3600.0, "{long:?}");
        assert_eq!(long.time_driver, "params.generations");
    }
}
