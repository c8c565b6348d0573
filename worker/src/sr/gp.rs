//! The genetic-programming loop (thesis 4.2, Table 4.2): a population of trees, each with its
//! parameters calibrated per dataset by the local search, evolved by subtree crossover, point
//! mutation and tree mutation with elitism; oversized offspring are replaced by new random
//! trees (the thesis's filter function).
//!
//! Determinism: every offspring draws from its own stream `Rng::derive(seed, [generation,
//! index])` and is built only from the previous (read-only) population, so results are the same
//! bits whatever the number of rayon threads. A time limit is the one exception: where the
//! search stops then depends on the machine's speed.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::eval::{Data, Evaluator};
use std::collections::HashMap;

use super::expr::{Expr, Func, Node};
use super::format::MAX_FORMULA_NODES;
use super::interval::Validity;
use super::local_search::{Effort, LocalSearch, fit_all};
use super::tree::Grammar;
use crate::progress::{Cancelled, Ctx};
use crate::rng::Rng;

/// Settings of one run (from `SrParams`).
#[derive(Debug, Clone)]
pub struct GpSettings {
    pub grammar: Grammar,
    pub population: usize,
    pub generations: usize,
    pub max_nodes: usize,
    pub initial_max_depth: usize,
    pub local_search: LocalSearch,
    pub tournament_size: usize,
    pub elite: usize,
    /// Probabilities of crossover and point mutation; the rest is tree mutation.
    pub p_crossover: f64,
    pub p_point_mutation: f64,
    pub time_limit_s: Option<f64>,
    pub target_mse: Option<f64>,
    /// Evaluate every tree t as k_a + k_b t with two extra parameters (see [`scaled`]).
    pub linear_scaling: bool,
    /// Trees with a pole, a sign change of a log/pow/sqrt base, an overflow or values beyond
    /// the magnitude limit anywhere in a dataset's box are penalised (fitness times
    /// [`INVALID_PENALTY`]: they may still breed, as stepping stones) and kept out of the hall
    /// of fame, so no reported formula has one.
    pub validity: Option<Validity>,
    /// The variable names (inputs then lags), for the best formula in the progress message.
    pub names: Vec<String>,
}

/// The tree as fitted with linear scaling: `t * k[n] + k[n + 1]`, n = the grammar's number of
/// parameters (the two scaling parameters come after k1..k_n in every parameter vector).
pub fn scaled(e: &Expr, n: usize) -> Expr {
    let mut nodes = e.nodes.clone();
    nodes.extend([
        Node::Param(n as u8),
        Node::Func(Func::Mul),
        Node::Param(n as u8 + 1),
        Node::Func(Func::Add),
    ]);
    Expr::new(nodes)
}

/// A structure with its parameters per dataset (all `max_params` of them, used or not, so that
/// offspring inherit calibrated values) and its fitness (thesis Sec. 5.5) on the training rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Individual {
    pub expr: Expr,
    pub params: Vec<Vec<f64>>,
    pub fitness: f64,
    /// Valid over the datasets' boxes (`GpSettings::validity`); only valid trees enter the
    /// hall of fame.
    pub valid: bool,
}

/// One generation's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct GenerationStats {
    pub generation: usize,
    /// Best training fitness (sum of the datasets' MSEs).
    pub best_fitness: f64,
    /// Median training fitness of the population (+inf counts as the worst).
    pub median_fitness: f64,
    /// Size (`Expr::complexity`) of the best tree, and the population's mean size.
    pub best_nodes: usize,
    pub mean_nodes: f64,
    pub elapsed_s: f64,
}

/// Why the search ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    Generations,
    TargetMse,
    TimeLimit,
}

/// What the search found.
#[derive(Debug, Clone)]
pub struct GpOutcome {
    /// Best individual of every tree size (index = `Expr::complexity`) seen during the run.
    pub hall_of_fame: Vec<Option<Individual>>,
    pub history: Vec<GenerationStats>,
    pub trees_evaluated: u64,
    pub effort: Effort,
    pub node_evaluations: u64,
    /// Offspring identical to a member of the parent population: their fit was reused.
    pub duplicates_reused: u64,
    pub stop: StopReason,
}

/// Factor on the fitness of a tree that is not valid over the boxes (see `GpSettings::validity`).
pub const INVALID_PENALTY: f64 = 2.0;

/// Better: lower fitness, ties broken by the smaller size (`Expr::complexity`; lexicographic
/// parsimony).
fn better(a: &Individual, b: &Individual) -> bool {
    a.fitness < b.fitness || (a.fitness == b.fitness && a.expr.complexity() < b.expr.complexity())
}

fn order(a: &Individual, b: &Individual) -> std::cmp::Ordering {
    a.fitness
        .total_cmp(&b.fitness)
        .then(a.expr.complexity().cmp(&b.expr.complexity()))
}

struct Evaluated {
    ind: Individual,
    effort: Effort,
    node_evals: u64,
    reused: bool,
}

/// Exact identity of a structure (constants by their bits), for reusing fits of duplicates.
fn key(e: &Expr) -> Vec<u64> {
    e.nodes
        .iter()
        .map(|n| match *n {
            Node::Var(v) => v as u64,
            Node::Param(p) => (1 << 62) | p as u64,
            Node::Func(f) => (2 << 62) | f as u64,
            Node::Const(c) => c.to_bits() ^ (3 << 62),
        })
        .collect()
}

/// Fits and scores one tree; `None` if the run was cancelled or ran out of time.
fn evaluate(
    ev: &mut Evaluator,
    s: &GpSettings,
    train: &[Data],
    expr: Expr,
    mut params: Vec<Vec<f64>>,
    stop: &dyn Fn() -> bool,
) -> Option<Evaluated> {
    if stop() {
        return None;
    }
    let mut effort = Effort::default();
    let before = ev.node_evals;
    let scaled_expr = s.linear_scaling.then(|| scaled(&expr, s.grammar.params));
    let fitted = scaled_expr.as_ref().unwrap_or(&expr);
    let mut fitness = fit_all(ev, fitted, train, &mut params, s.local_search, &mut effort);
    let valid = !(fitness.is_finite()
        && s.validity
            .as_ref()
            .is_some_and(|v| v.check(fitted, &params).is_err()));
    if !valid {
        fitness *= INVALID_PENALTY;
    }
    Some(Evaluated {
        ind: Individual {
            expr,
            params,
            fitness,
            valid,
        },
        effort,
        node_evals: ev.node_evals - before,
        reused: false,
    })
}

/// Initial parameter values uniform in [-1, 1] (thesis 4.2); scaling parameters start at
/// slope 1, offset 0.
fn random_params(s: &GpSettings, rng: &mut Rng, datasets: usize) -> Vec<Vec<f64>> {
    let n = s.grammar.params;
    (0..datasets)
        .map(|_| {
            let mut v: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
            if s.linear_scaling {
                v.extend([1.0, 0.0]);
            }
            v
        })
        .collect()
}

fn tournament<'a>(pop: &'a [Individual], size: usize, rng: &mut Rng) -> &'a Individual {
    let mut best = &pop[rng.below(pop.len())];
    for _ in 1..size {
        let c = &pop[rng.below(pop.len())];
        if better(c, best) {
            best = c;
        }
    }
    best
}

/// One offspring: parents by tournament, then crossover, point or tree mutation; oversized
/// offspring are replaced by a new random tree. Parameters are inherited from the first parent.
fn offspring(
    s: &GpSettings,
    pop: &[Individual],
    rng: &mut Rng,
    datasets: usize,
) -> (Expr, Vec<Vec<f64>>) {
    let g = &s.grammar;
    let a = tournament(pop, s.tournament_size, rng);
    let u = rng.uniform();
    let expr = if u < s.p_crossover {
        let b = tournament(pop, s.tournament_size, rng);
        g.crossover(&a.expr, &b.expr, rng)
    } else if u < s.p_crossover + s.p_point_mutation {
        g.point_mutation(&a.expr, rng)
    } else {
        g.tree_mutation(&a.expr, rng, s.initial_max_depth, s.max_nodes)
    };
    if expr.complexity() > s.max_nodes || expr.len() > MAX_FORMULA_NODES {
        let fresh = g.random_tree(rng, s.initial_max_depth, s.max_nodes);
        return (fresh, random_params(s, rng, datasets));
    }
    (expr, a.params.clone())
}

/// Runs the search on the training datasets.
pub fn evolve(
    s: &GpSettings,
    train: &[Data],
    seed: u64,
    ctx: &Ctx,
) -> Result<GpOutcome, Cancelled> {
    let start = Instant::now();
    // The search's own limit, or the service's wall-clock limit of the job.
    let out_of_time = || {
        ctx.time_up()
            || s.time_limit_s
                .is_some_and(|t| start.elapsed().as_secs_f64() >= t)
    };
    let stop = || ctx.is_cancelled() || out_of_time();
    let datasets = train.len();
    let mut out = GpOutcome {
        hall_of_fame: vec![None; s.max_nodes + 1],
        history: Vec::new(),
        trees_evaluated: 0,
        effort: Effort::default(),
        node_evaluations: 0,
        duplicates_reused: 0,
        stop: StopReason::Generations,
    };

    // Generation 0: ramped half-and-half trees, parameters random in [-1, 1]. A time limit
    // lets it finish, so a limited search always has a formula to report; a cancel stops it
    // before the next tree is built, so a huge population is cancelled within a second.
    let cancelled = || ctx.is_cancelled();
    let results: Vec<Option<Evaluated>> = (0..s.population)
        .into_par_iter()
        .map_init(Evaluator::new, |ev, i| {
            if cancelled() {
                return None;
            }
            let mut rng = Rng::derive(seed, &[0, i as u64]);
            // New trees are bounded by their nodes, offspring by their size (`Expr::complexity`):
            // weighted variables grow by crossover. Bounding new trees by size too gave the
            // planted suite 8/7/6 exact with a distractor, against 8/8/7.
            let expr = s
                .grammar
                .random_tree(&mut rng, s.initial_max_depth, s.max_nodes);
            let params = random_params(s, &mut rng, datasets);
            evaluate(ev, s, train, expr, params, &cancelled)
        })
        .collect();
    ctx.check()?;
    let Some(mut pop) = absorb(&mut out, results) else {
        // Only a cancel skips a tree of generation 0, and `check` above returned it.
        return Err(Cancelled);
    };
    record(&mut out, &pop, 0, start, s, ctx);

    for generation in 1..=s.generations {
        if s.target_mse
            .is_some_and(|t| out.history.last().is_some_and(|h| h.best_fitness <= t))
        {
            out.stop = StopReason::TargetMse;
            break;
        }
        if out_of_time() {
            out.stop = StopReason::TimeLimit;
            break;
        }
        pop.sort_by(order);
        let elite = s.elite.min(pop.len());
        let parents = &pop;
        let known: HashMap<Vec<u64>, usize> = pop
            .iter()
            .enumerate()
            .map(|(i, ind)| (key(&ind.expr), i))
            .collect();
        let results: Vec<Option<Evaluated>> = (elite..s.population)
            .into_par_iter()
            .map_init(Evaluator::new, |ev, i| {
                if stop() {
                    return None;
                }
                let mut rng = Rng::derive(seed, &[generation as u64, i as u64]);
                let (expr, params) = offspring(s, parents, &mut rng, datasets);
                if let Some(&j) = known.get(&key(&expr)) {
                    let ind = parents[j].clone();
                    return Some(Evaluated {
                        ind,
                        effort: Effort::default(),
                        node_evals: 0,
                        reused: true,
                    });
                }
                evaluate(ev, s, train, expr, params, &stop)
            })
            .collect();
        ctx.check()?;
        let Some(children) = absorb(&mut out, results) else {
            out.stop = StopReason::TimeLimit;
            break;
        };
        pop.truncate(elite);
        pop.extend(children);
        record(&mut out, &pop, generation, start, s, ctx);
    }
    if out.stop == StopReason::Generations
        && s.target_mse
            .is_some_and(|t| out.history.last().is_some_and(|h| h.best_fitness <= t))
    {
        out.stop = StopReason::TargetMse;
    }
    Ok(out)
}

/// Takes a complete generation's results (`None` if any was skipped by a stop request).
fn absorb(out: &mut GpOutcome, results: Vec<Option<Evaluated>>) -> Option<Vec<Individual>> {
    let all: Option<Vec<Evaluated>> = results.into_iter().collect();
    let all = all?;
    let mut pop = Vec::with_capacity(all.len());
    for r in all {
        if r.reused {
            out.duplicates_reused += 1;
            pop.push(r.ind);
            continue;
        }
        out.trees_evaluated += 1;
        out.effort.calls += r.effort.calls;
        out.effort.evaluations += r.effort.evaluations;
        out.node_evaluations += r.node_evals;
        let size = r.ind.expr.complexity();
        if r.ind.fitness.is_finite() && r.ind.valid {
            let slot = &mut out.hall_of_fame[size];
            if slot.as_ref().is_none_or(|h| r.ind.fitness < h.fitness) {
                *slot = Some(r.ind.clone());
            }
        }
        pop.push(r.ind);
    }
    Some(pop)
}

fn record(
    out: &mut GpOutcome,
    pop: &[Individual],
    generation: usize,
    start: Instant,
    s: &GpSettings,
    ctx: &Ctx,
) {
    let best = pop
        .iter()
        .reduce(|a, b| if better(b, a) { b } else { a })
        .expect("non-empty population");
    let mut f: Vec<f64> = pop.iter().map(|i| i.fitness).collect();
    f.sort_by(f64::total_cmp);
    let stats = GenerationStats {
        generation,
        best_fitness: best.fitness,
        median_fitness: f[f.len() / 2],
        best_nodes: best.expr.complexity(),
        mean_nodes: pop.iter().map(|i| i.expr.complexity()).sum::<usize>() as f64
            / pop.len() as f64,
        elapsed_s: start.elapsed().as_secs_f64(),
    };
    // The search is the job's first 95 %; simplification and the front follow (`sr::run`).
    ctx.report(
        0.95 * generation as f64 / s.generations.max(1) as f64,
        "evolving",
        || {
            format!(
                "generation {generation} of {}: best fitness {:.6e}, best formula {}",
                s.generations,
                stats.best_fitness,
                super::format::text(&best.expr, &s.names)
            )
        },
        &[
            ("generation", generation as f64),
            ("best", stats.best_fitness),
            ("median", stats.median_fitness),
            ("best_nodes", stats.best_nodes as f64),
            ("mean_nodes", stats.mean_nodes),
        ],
    );
    out.history.push(stats);
}
