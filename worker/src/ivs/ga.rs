//! The genetic search over input subsets (thesis 4.1, Fig. 4.2, Table 4.1, eqs. (4.1), (4.2)).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::fitness::{Evaluation, Fitness};
use crate::progress::{Cancelled, Ctx};
use crate::rng::Rng;

const INIT_KEY: u64 = 0x494E_4954;
const BREED_KEY: u64 = 0x0042_5245_4544;

/// How a mutation child is made from its parent with the asymmetric rates r01 = n_des / n_tot
/// (4.1) and r10 = 1 - n_des / n_tot (4.2). The thesis's wording ("point mutations ... where
/// randomly chosen bits are mutated") allows both readings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Mutation {
    /// One randomly chosen position per child, flipped with its rate (r01 if it is 0, r10 if
    /// it is 1): children stay close to their parents and drift toward n_des inputs.
    Point,
    /// Every bit flips with its rate: the expected number of ones after mutation is about n_des
    /// whatever the parent, so mutants are nearly random strings.
    PerBit,
}

/// The operators' settings.
#[derive(Debug, Clone, PartialEq)]
pub struct GaSettings {
    pub population: usize,
    pub generations: usize,
    /// Individuals copied unchanged (elitism fraction 0.1 of Table 4.1).
    pub elite: usize,
    /// Children made by crossover (crossover fraction 0.25); the rest of the population
    /// (mutation fraction 0.65) are mutation children.
    pub crossover: usize,
    pub n_desired: usize,
    pub mutation: Mutation,
    pub seed: u64,
}

impl GaSettings {
    /// r01 (4.1) and r10 (4.2) for `n_tot` candidates.
    pub fn rates(&self, n_tot: usize) -> (f64, f64) {
        let r01 = (self.n_desired as f64 / n_tot as f64).min(1.0);
        (r01, 1.0 - r01)
    }
}

/// One generation of the search, as streamed in progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct GenerationStats {
    pub generation: usize,
    /// Lowest fitness J in the population.
    pub best: f64,
    /// Mean fitness J of the population.
    pub mean: f64,
    /// Number of distinct subsets in the population.
    pub distinct: usize,
    /// Networks trained so far.
    pub networks: usize,
    /// Cache hits so far.
    pub cache_hits: usize,
}

/// What the search leaves behind.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Every subset evaluated, with its fitness (the thesis's memory of evaluated selections).
    pub cache: BTreeMap<Vec<bool>, Evaluation>,
    pub history: Vec<GenerationStats>,
    pub networks: usize,
    /// Lookups of an individual whose subset was already evaluated (elites included).
    pub cache_hits: usize,
}

/// Initial population: every bit set with probability n_des / n_tot, so individuals start
/// around the desired size (a 50 % start would put most of them at n_tot / 2 inputs, heavily
/// penalised by (4.4)).
fn initial(settings: &GaSettings, n: usize) -> Vec<Vec<bool>> {
    let mut rng = Rng::derive(settings.seed, &[INIT_KEY]);
    let (r01, _) = settings.rates(n);
    (0..settings.population)
        .map(|_| (0..n).map(|_| rng.uniform() < r01).collect())
        .collect()
}

/// Stochastic uniform selection (MATLAB's `selectionstochunif` on `fitscalingrank`): ranks
/// are scaled to 1 / sqrt(rank), laid out on a line, and `count` equally spaced pointers with
/// one random offset pick the parents, which are then shuffled. `order` is the population
/// sorted best first.
pub fn stochastic_uniform(order: &[usize], count: usize, rng: &mut Rng) -> Vec<usize> {
    if count == 0 {
        return vec![];
    }
    let scaled: Vec<f64> = (1..=order.len()).map(|r| 1.0 / (r as f64).sqrt()).collect();
    let total: f64 = scaled.iter().sum();
    let step = total / count as f64;
    let mut pointer = rng.uniform() * step;
    let (mut i, mut edge) = (0, scaled[0]);
    let mut parents = Vec::with_capacity(count);
    for _ in 0..count {
        while pointer >= edge && i + 1 < order.len() {
            i += 1;
            edge += scaled[i];
        }
        parents.push(order[i]);
        pointer += step;
    }
    rng.shuffle(&mut parents);
    parents
}

/// Scattered (stochastic uniform) crossover: each bit from one parent or the other with equal odds.
pub fn scattered(a: &[bool], b: &[bool], rng: &mut Rng) -> Vec<bool> {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| if rng.uniform() < 0.5 { x } else { y })
        .collect()
}

/// A mutation child with rates r01 (4.1) and r10 (4.2), read as `kind` says.
pub fn mutate(parent: &[bool], kind: Mutation, r01: f64, r10: f64, rng: &mut Rng) -> Vec<bool> {
    let mut child = parent.to_vec();
    let flip = |bit: &mut bool, rng: &mut Rng| {
        let rate = if *bit { r10 } else { r01 };
        if rng.uniform() < rate {
            *bit = !*bit;
        }
    };
    match kind {
        Mutation::Point => {
            if !child.is_empty() {
                let i = rng.below(child.len());
                flip(&mut child[i], rng);
            }
        }
        Mutation::PerBit => child.iter_mut().for_each(|b| flip(b, rng)),
    }
    child
}

/// The next generation (Fig. 4.2): elites, crossover children, mutation children.
fn breed(
    settings: &GaSettings,
    population: &[Vec<bool>],
    fitness: &[f64],
    generation: usize,
) -> Vec<Vec<bool>> {
    let mut order: Vec<usize> = (0..population.len()).collect();
    order.sort_by(|&a, &b| fitness[a].total_cmp(&fitness[b]).then(a.cmp(&b)));
    let mut rng = Rng::derive(settings.seed, &[BREED_KEY, generation as u64]);
    let elite = settings.elite.min(population.len());
    let crossover = settings.crossover.min(settings.population - elite);
    let mutants = settings.population - elite - crossover;
    let parents = stochastic_uniform(&order, 2 * crossover + mutants, &mut rng);
    let (r01, r10) = settings.rates(population[0].len());
    let mut next: Vec<Vec<bool>> = order[..elite]
        .iter()
        .map(|&i| population[i].clone())
        .collect();
    for pair in parents[..2 * crossover].chunks(2) {
        next.push(scattered(
            &population[pair[0]],
            &population[pair[1]],
            &mut rng,
        ));
    }
    for &p in &parents[2 * crossover..] {
        next.push(mutate(
            &population[p],
            settings.mutation,
            r01,
            r10,
            &mut rng,
        ));
    }
    next
}

/// Runs the search over `n` candidates. Each generation evaluates the subsets not yet in the
/// cache in parallel (each evaluation depends only on its subset, see [`Fitness::evaluate`]),
/// then fills the cache in first-occurrence order, so the result does not depend on the number
/// of threads. Checks cancellation every generation and inside the evaluations.
pub fn search(
    settings: &GaSettings,
    n: usize,
    fitness: &Fitness,
    ctx: &Ctx,
) -> Result<Outcome, Cancelled> {
    let mut out = Outcome {
        cache: BTreeMap::new(),
        history: Vec::new(),
        networks: 0,
        cache_hits: 0,
    };
    let mut population = initial(settings, n);
    for generation in 0..settings.generations {
        ctx.check()?;
        // The service's time limit: keep the generations evaluated so far (their front).
        if generation > 0 && ctx.time_up() {
            break;
        }
        let mut seen = BTreeSet::new();
        let mut new = Vec::new();
        for s in &population {
            if out.cache.contains_key(s) || !seen.insert(s) {
                out.cache_hits += 1;
            } else {
                new.push(s.clone());
            }
        }
        let cancel = ctx.cancel_flag();
        let done = AtomicUsize::new(0);
        let evaluated: Vec<Option<Evaluation>> = new
            .par_iter()
            .map(|s| {
                let e = (!cancel.is_cancelled()).then(|| fitness.evaluate(s, cancel));
                // Progress inside a long batch (throttled by `Ctx`); not part of the result.
                let done = done.fetch_add(1, Ordering::Relaxed) + 1;
                let fraction = (generation as f64 + done as f64 / new.len() as f64)
                    / settings.generations as f64;
                let message = || {
                    format!(
                        "generation {}: {done} of {} new subsets evaluated",
                        generation + 1,
                        new.len()
                    )
                };
                ctx.report(
                    fraction,
                    "evaluate",
                    message,
                    &[
                        ("generation", generation as f64),
                        ("evaluated", done as f64),
                    ],
                );
                e
            })
            .collect();
        ctx.check()?;
        out.networks += new.len() * fitness.networks_per_subset();
        for (s, e) in new.into_iter().zip(evaluated) {
            out.cache.insert(s, e.ok_or(Cancelled)?);
        }
        let values: Vec<f64> = population.iter().map(|s| out.cache[s].fitness).collect();
        let stats = GenerationStats {
            generation,
            best: values.iter().copied().fold(f64::INFINITY, f64::min),
            mean: values.iter().sum::<f64>() / values.len() as f64,
            distinct: population.iter().collect::<BTreeSet<_>>().len(),
            networks: out.networks,
            cache_hits: out.cache_hits,
        };
        ctx.report(
            (generation + 1) as f64 / settings.generations as f64,
            "search",
            || {
                format!(
                    "generation {} of {}: best {:.5}",
                    generation + 1,
                    settings.generations,
                    stats.best
                )
            },
            &[
                ("best", stats.best),
                ("mean", stats.mean),
                ("distinct", stats.distinct as f64),
                ("networks", stats.networks as f64),
                ("cache_hits", stats.cache_hits as f64),
                ("generation", generation as f64),
            ],
        );
        out.history.push(stats);
        if generation + 1 < settings.generations {
            population = breed(settings, &population, &values, generation);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_mutation_flips_at_most_one_bit_and_per_bit_rates_match_4_1_and_4_2() {
        let mut rng = Rng::new(2);
        let parent: Vec<bool> = (0..40).map(|i| i < 3).collect();
        let (r01, r10) = (3.0 / 40.0, 37.0 / 40.0);
        let (mut ones, mut zeros, trials) = (0usize, 0usize, 20_000);
        for _ in 0..trials {
            let c = mutate(&parent, Mutation::Point, r01, r10, &mut rng);
            assert!(c.iter().zip(&parent).filter(|(a, b)| a != b).count() <= 1);
            let c = mutate(&parent, Mutation::PerBit, r01, r10, &mut rng);
            ones += c[..3].iter().filter(|b| !**b).count();
            zeros += c[3..].iter().filter(|b| **b).count();
        }
        let rate10 = ones as f64 / (3 * trials) as f64;
        let rate01 = zeros as f64 / (37 * trials) as f64;
        assert!(
            (rate10 - r10).abs() < 0.01 && (rate01 - r01).abs() < 0.005,
            "{rate10} {rate01}"
        );
    }

    #[test]
    fn stochastic_uniform_favours_good_ranks_and_scattered_mixes_parents() {
        let order: Vec<usize> = (0..100).rev().collect();
        let picks = stochastic_uniform(&order, 100, &mut Rng::new(4));
        assert_eq!(picks.len(), 100);
        let best = picks.iter().filter(|&&p| p == 99).count();
        let worst = picks.iter().filter(|&&p| p == 0).count();
        // SUS gives every rank the floor or ceiling of its expected count: 100 / sum(1/sqrt(r)) = 5.4.
        assert!(
            (5..=6).contains(&best) && worst <= 1,
            "best {best} worst {worst}"
        );
        let (a, b) = (vec![true; 200], vec![false; 200]);
        let c = scattered(&a, &b, &mut Rng::new(5));
        let from_a = c.iter().filter(|x| **x).count();
        assert!((70..130).contains(&from_a), "{from_a}");
    }
}
