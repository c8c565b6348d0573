//! `sr` benchmarks, one run, figures as ratios against baselines measured in this process:
//!
//! 1. interpreter throughput (node evaluations per second on 300 rows, random trees <= 35
//!    nodes over + - * / exp pow) against a naive recursive Box-tree interpreter;
//! 2. LM against Nelder-Mead per tree (time and final MSE; decides the default);
//! 3. the thesis-scale job (population 1000, 100 generations, two datasets of 300 points,
//!    8 parameters) on this machine's cores (the thesis needed > 50 h).
//!
//! The comparison with Operon and the gas-turbine NOx data are in `sr_operon.rs`.
//!
//! `cargo bench --bench sr -- [interp] [ls] [thesis]` runs a subset.

#[path = "common/sr.rs"]
mod common;
use common::{columns, cpu_seconds, dataset, interpreter_set, sr};

use std::hint::black_box;
use std::time::Instant;

use calib_worker::method::DatasetInput;
use calib_worker::rng::Rng;
use calib_worker::sr::eval::{Data, Evaluator};
use calib_worker::sr::expr::{Expr, Func, Node, children};
use calib_worker::sr::local_search::{Effort, LocalSearch, Method, fit};
use calib_worker::sr::tree::Grammar;
use calib_worker::sr::{SrParams, SrResult};

/// The baseline: a boxed tree evaluated row by row by recursion, with std's exp and ln.
enum BoxTree {
    Var(usize),
    Const(f64),
    Un(Func, Box<BoxTree>),
    Bin(Func, Box<BoxTree>, Box<BoxTree>),
}

impl BoxTree {
    fn from(e: &Expr, i: usize) -> BoxTree {
        let ([a, b], arity) = children(&e.nodes, i);
        match (e.nodes[i], arity) {
            (Node::Var(v), _) => BoxTree::Var(v as usize),
            (Node::Const(c), _) => BoxTree::Const(c),
            (Node::Param(_), _) => BoxTree::Const(0.5),
            (Node::Func(f), 1) => BoxTree::Un(f, Box::new(BoxTree::from(e, a))),
            (Node::Func(f), _) => BoxTree::Bin(
                f,
                Box::new(BoxTree::from(e, a)),
                Box::new(BoxTree::from(e, b)),
            ),
        }
    }
    fn eval(&self, x: &[Vec<f64>], r: usize) -> f64 {
        match self {
            BoxTree::Var(v) => x[*v][r],
            BoxTree::Const(c) => *c,
            BoxTree::Un(f, a) => {
                let a = a.eval(x, r);
                match f {
                    Func::Exp => a.exp(),
                    Func::Neg => -a,
                    _ => unreachable!(),
                }
            }
            BoxTree::Bin(f, a, b) => {
                let (a, b) = (a.eval(x, r), b.eval(x, r));
                match f {
                    Func::Add => a + b,
                    Func::Sub => a - b,
                    Func::Mul => a * b,
                    Func::Div => {
                        if b == 0.0 {
                            a
                        } else {
                            a / b
                        }
                    }
                    Func::Pow => (b * a.abs().ln()).exp(),
                    _ => unreachable!(),
                }
            }
        }
    }
}

fn interpreter() {
    println!(
        "== 1. interpreter: node evaluations per second, 300 rows, random trees <= 35 nodes (+ - * / exp pow), 1 thread"
    );
    let (x, trees) = interpreter_set();
    let refs: Vec<&[f64]> = x.iter().map(Vec::as_slice).collect();
    let data = Data::new(&refs, &x[0]);
    let nodes: usize = trees.iter().map(Expr::len).sum();
    println!(
        "   {} trees, mean {:.1} nodes",
        trees.len(),
        nodes as f64 / trees.len() as f64
    );
    let work = |reps: usize| (nodes * 300 * reps) as f64;

    // The machine is shared: rounds alternate the interpreters and the best round of each
    // counts, so that both are measured under the same (least) load.
    let mut ev = Evaluator::new();
    let boxed: Vec<BoxTree> = trees
        .iter()
        .map(|e| BoxTree::from(e, e.len() - 1))
        .collect();
    let used: Vec<u8> = vec![];
    let (mut jtj, mut jtr) = ([0.0; 64], [0.0; 8]);
    let (mut ours, mut naive, mut with_normal_eq) = (0.0f64, 0.0f64, 0.0f64);
    let mut s = 0.0;
    for _round in 0..5 {
        let t = Instant::now();
        for _ in 0..4 {
            for e in &trees {
                s += ev.sse(e, &data, &[]);
            }
        }
        ours = ours.max(work(4) / t.elapsed().as_secs_f64());
        let t = Instant::now();
        for e in &trees {
            s += ev.normal_equations(e, &data, &[], &used, &mut jtj, &mut jtr);
        }
        with_normal_eq = with_normal_eq.max(work(1) / t.elapsed().as_secs_f64());
        let t = Instant::now();
        for b in &boxed {
            for r in 0..300 {
                s += b.eval(&x, r);
            }
        }
        naive = naive.max(work(1) / t.elapsed().as_secs_f64());
    }
    black_box(s);
    println!("   this interpreter (forward + SSE):  {ours:.3e} node-evals/s");
    // Per function: chains of 34 nodes of one kind.
    for f in [Func::Add, Func::Mul, Func::Div, Func::Exp, Func::Pow] {
        let mut nodes = vec![Node::Var(0)];
        while nodes.len() + 2 <= 35 {
            if f.arity() == 2 {
                nodes.push(Node::Var((1 + nodes.len() % 4) as u16));
                nodes.push(Node::Func(f));
            } else {
                nodes.push(Node::Func(f));
            }
        }
        if f == Func::Exp {
            nodes.truncate(4); // exp(exp(exp(x))) overflows beyond
            nodes = [nodes.clone(), nodes.clone(), vec![Node::Func(Func::Add)]].concat();
        }
        let e = Expr::new(nodes);
        let t = Instant::now();
        let reps = 20_000;
        for _ in 0..reps {
            s += ev.sse(&e, &data, &[]);
        }
        let rate = (e.len() * 300 * reps) as f64 / t.elapsed().as_secs_f64();
        println!(
            "     chain of {:?} ({} nodes): {rate:.3e} node-evals/s",
            f,
            e.len()
        );
    }
    black_box(s);
    println!("   naive recursive Box tree:          {naive:.3e} node-evals/s");
    println!("   ratio this / naive:                {:.1}x", ours / naive);
    println!(
        "   forward + normal equations (no params, overhead of the LM path): {with_normal_eq:.3e} /s"
    );
    println!(
        "   vs Operon's 1.5e8-3.2e8 /s per core (sr-anchors.md, measured on this machine type): {:.1}x-{:.1}x",
        ours / 3.2e8,
        ours / 1.5e8
    );
}

/// Random trees with parameters fitted to a planted target: LM vs Nelder-Mead per tree.
fn local_search() {
    println!(
        "== 2. local search per tree: Levenberg-Marquardt vs Nelder-Mead (300 rows, 1 thread)"
    );
    let mut rng = Rng::new(2);
    let x = columns(300, 3, &mut rng);
    let y: Vec<f64> = (0..300)
        .map(|r| (x[0][r] * (x[2][r] + 0.5)).powf(0.3 * x[1][r]) + 0.02 * rng.normal())
        .collect();
    let refs: Vec<&[f64]> = x.iter().map(Vec::as_slice).collect();
    let data = Data::new(&refs, &y);
    let g = Grammar::new(
        &[Func::Add, Func::Mul, Func::Div, Func::Exp, Func::Pow],
        3,
        8,
    );
    let trees: Vec<Expr> = (0..3000)
        .map(|_| g.random_tree(&mut rng, 6, 25))
        .filter(|e| !e.params_used().is_empty())
        .take(500)
        .collect();
    let starts: Vec<Vec<f64>> = (0..trees.len())
        .map(|_| (0..8).map(|_| rng.range(-1.0, 1.0)).collect())
        .collect();
    let mut ev = Evaluator::new();
    let mut run = |method, iterations| {
        let ls = LocalSearch { method, iterations };
        let t = Instant::now();
        let mut mses = Vec::new();
        let mut effort = Effort::default();
        for (e, s) in trees.iter().zip(&starts) {
            let mut p = s.clone();
            mses.push(fit(&mut ev, e, &data, &mut p, &e.params_used(), ls, &mut effort) / 300.0);
        }
        (t.elapsed().as_secs_f64() / trees.len() as f64, mses)
    };
    let configs = [
        ("LM 10 it", Method::LevenbergMarquardt, 10),
        ("LM 50 it", Method::LevenbergMarquardt, 50),
        ("NM 100 ev", Method::NelderMead, 100),
        ("NM 1000 ev", Method::NelderMead, 1000),
    ];
    let results: Vec<(f64, Vec<f64>)> = configs.iter().map(|c| run(c.1, c.2)).collect();
    let base = &results[3];
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "   {} trees with parameters; baseline = NM 1000 evaluations",
        trees.len()
    );
    for (c, (t, m)) in configs.iter().zip(&results) {
        let better = m.iter().zip(&base.1).filter(|(a, b)| a <= b).count();
        let finite = m.iter().filter(|v| v.is_finite()).count();
        let mut ratio: Vec<f64> = m
            .iter()
            .zip(&base.1)
            .filter(|(a, b)| a.is_finite() && b.is_finite() && **b > 0.0)
            .map(|(a, b)| a / b)
            .collect();
        println!(
            "   {:<10} {:>8.1} us/tree  time ratio {:>6.3}  median MSE ratio {:.4}  <= baseline on {:>3}/{}  finite {}",
            c.0,
            t * 1e6,
            t / base.0,
            median(&mut ratio),
            better,
            m.len(),
            finite
        );
    }
}

fn report(r: &SrResult) {
    println!("   formula ({} nodes): {}", r.formula.nodes, r.formula.text);
    for d in &r.datasets {
        let v = d.validation.as_ref();
        println!(
            "   {}: params {:?}; train R2 {:.4} MSE {:.4e}; validation R2 {:.4} MSE {:.4e}",
            d.name,
            d.parameters,
            d.train.r2,
            d.train.mse,
            v.map_or(f64::NAN, |v| v.r2),
            v.map_or(f64::NAN, |v| v.mse)
        );
    }
    let c = &r.counts;
    println!(
        "   {} generations ({:?}), {} trees, {} local searches, {:.3e} node-evals in {:.1} s ({:.3e} node-evals/s overall)",
        c.generations,
        r.stop,
        c.trees_evaluated,
        c.local_search_calls,
        c.node_evaluations as f64,
        c.elapsed_s,
        c.node_evaluations as f64 / c.elapsed_s
    );
    println!(
        "   Pareto front (nodes: validation fitness): {}",
        r.pareto_front
            .iter()
            .map(|p| format!("{}: {:.3e}", p.nodes, p.validation_fitness))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// Thesis-scale: NOx correction-factor structure (5.14)-(5.16) planted in two synthetic
/// "engines" (different parameters), 300 points each, 3 % noise.
fn thesis_scale() {
    println!(
        "== 3. thesis-scale job: population 1000, 100 generations, 2 datasets x 300 points, 8 parameters, {} threads",
        rayon::current_num_threads()
    );
    let mut rng = Rng::new(3);
    let engines = [
        ("light-duty", [0.8, -0.6, 0.5, 1.2, 0.9]),
        ("heavy-duty", [0.5, -0.3, 0.8, 1.0, 1.3]),
    ];
    let inputs: Vec<DatasetInput> = engines
        .iter()
        .map(|(name, k)| {
            let phi: Vec<f64> = (0..300).map(|_| rng.range(0.8, 1.2)).collect();
            let xair: Vec<f64> = (0..300).map(|_| rng.range(0.8, 1.2)).collect();
            let me: Vec<f64> = (0..300).map(|_| rng.range(0.8, 1.2)).collect();
            let cm: Vec<f64> = (0..300).map(|_| rng.range(5.0, 15.0)).collect();
            let pmf: Vec<f64> = (0..300).map(|_| rng.range(2.0, 20.0)).collect();
            // (5.14)-(5.16) with a, b as in the thesis: ((phi x (x + k3)))^(k5 a b),
            // a = (phi / x)^(k2 me + k1), b = phi / c_m + k4.
            let y: Vec<f64> = (0..300)
                .map(|r| {
                    let a = (phi[r] / xair[r]).powf(k[1] * me[r] + k[0]);
                    let b = phi[r] / cm[r] + k[3];
                    (phi[r] * xair[r] * (xair[r] + k[2]))
                        .abs()
                        .powf(k[4] * a * b)
                        * (1.0 + 0.03 * rng.normal())
                })
                .collect();
            let cols = vec![
                ("gamma_nox".into(), y),
                ("c_m".into(), cm),
                ("p_mf".into(), pmf),
                ("gamma_m_e".into(), me),
                ("gamma_x_air".into(), xair),
                ("gamma_phi_b50".into(), phi),
            ];
            dataset(name, cols)
        })
        .collect();
    let p = SrParams::new(
        "gamma_nox",
        &["c_m", "p_mf", "gamma_m_e", "gamma_x_air", "gamma_phi_b50"],
    );
    let (t, cpu0) = (Instant::now(), cpu_seconds());
    let r = sr(p, &inputs, 11);
    let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - cpu0);
    report(&r);
    let threads = rayon::current_num_threads() as f64;
    println!(
        "   wall time {wall:.1} s, CPU time {cpu:.1} s (= {:.2} of {threads} cores busy: the machine is shared)",
        cpu / wall
    );
    println!(
        "   thesis: > 50 h = {:.0} s per input combination; ratio thesis / this > {:.0}x (wall), > {:.0}x (CPU time / {threads} cores)",
        50.0 * 3600.0,
        50.0 * 3600.0 / wall,
        50.0 * 3600.0 / (cpu / threads)
    );
    // The noise floor: (3 % of y)^2 on average.
    for d in &r.datasets {
        let floor: f64 = d
            .validation_points
            .measured
            .iter()
            .map(|y| (0.03 * y).powi(2))
            .sum::<f64>()
            / d.validation_points.measured.len() as f64;
        println!(
            "   {}: validation MSE / noise floor = {:.3}",
            d.name,
            d.validation.as_ref().map_or(f64::NAN, |v| v.mse) / floor
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let want = |name: &str| args.is_empty() || args.iter().any(|a| a == name);
    if want("interp") {
        interpreter();
    }
    if want("ls") {
        local_search();
    }
    if want("thesis") {
        thesis_scale();
    }
}
