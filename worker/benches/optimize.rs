//! Speed of the `optimize` solver. Prints ratios against baselines measured in this
//! process:
//! - cost evaluations per second of the parallel finite-difference gradient on an 80-parameter
//!   problem whose single evaluation costs about as much as a 4 s engine simulation (a toy load
//!   step at a 50 us step, a few ms), on 1 thread vs all threads;
//! - evaluations the projected-gradient baseline needs to reach the cost the quasi-Newton
//!   solver converges to (80-variable separable problem, and the toy load step at a coarse
//!   step so the run stays short);
//! - the engine (light-duty virtual engine, case 1, load step 20 -> 80 % at 2250 rpm): one cost
//!   evaluation (a simulation to the end of the window 0.3-2.3 s with ground-truth emissions) as
//!   the unit; the exact gradient in equivalent evaluations beside a finite-difference
//!   gradient restarting every perturbed run at t0 on 1 thread (the baseline), restarting it
//!   where its segment opens on 1 thread, and on all threads; the job (default budget) with all
//!   four inputs (u_vtg, u_egr, p_f, u_soi: 80 parameters at 100 ms, grids 0.4/0.2/0.1 s) and
//!   with u_vtg, u_egr, each with the exact gradient and with forward differences (the previous
//!   default) in the same run: wall times, final costs, the totals beside each other and beside
//!   the thesis's Table 7.5; the exact job also on one thread (the same bits). The exact gradient
//!   records the run in two halves on two threads; the previous one-tape recording (1 thread)
//!   is timed beside it, and the exact job again with every grid converged to the final
//!   tolerance (the previous refinement rule) beside the default coarse-grid tolerance. Each
//!   job prints its wall and CPU time and the load average (the machine may be shared).
//! - the window's end: the default jobs of the load step and the load drop (and the load drop
//!   with u_soi alone) with the window cost alone (tail 0) and with the default tail: window
//!   and horizon totals, final cost, wall time (`-- window_end`: only this part).

use std::time::Instant;

use calib_worker::mvem::EngineParams;
use calib_worker::optimize::cost::TotalsRow;
use calib_worker::optimize::engine::{EngineCase, EngineProblem};
use calib_worker::optimize::params::{Case, OptimizeParams, OptimizeSpec};
use calib_worker::optimize::problem::{Parametrisation, TimeGrid, TransientProblem};
use calib_worker::optimize::run::{OptimizeResult, optimize};
use calib_worker::optimize::solver::{
    Differences, SolverOptions, SolverResult, gradient, minimize, minimize_projected_gradient,
};
use calib_worker::optimize::testproblems::{Separable, ToyLoadStep};
use calib_worker::progress::{CancelFlag, Ctx, Silent};

fn toy(dt: f64) -> ToyLoadStep {
    ToyLoadStep {
        par: Parametrisation::new(TimeGrid::with_step([0.3, 2.3], 0.1), 4),
        dt,
    }
}

fn start(p: &ToyLoadStep) -> Vec<f64> {
    p.par.sample(&ToyLoadStep::reference)
}

/// Forward differences (the problems' exact gradients off).
fn forward() -> SolverOptions {
    SolverOptions {
        differences: Differences::Forward,
        ..SolverOptions::default()
    }
}

/// Gradient evaluations per second on a pool of `threads`.
fn gradient_rate(p: &ToyLoadStep, threads: usize, reps: usize) -> f64 {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let x = start(p);
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    pool.install(|| {
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(gradient(p, &x, &forward(), &ctx).unwrap());
        }
        reps as f64 * (p.n() + 1) as f64 / t.elapsed().as_secs_f64()
    })
}

/// Evaluations the baseline needed to reach `cost`, or None.
fn evaluations_to_reach(r: &SolverResult, cost: f64) -> Option<usize> {
    r.history
        .iter()
        .find(|h| h.cost <= cost)
        .map(|h| h.evaluations)
}

fn compare(name: &str, p: &dyn TransientProblem, x0: &[f64], baseline_iterations: usize) {
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let t = Instant::now();
    let qn = minimize(
        p,
        x0,
        &SolverOptions {
            max_iterations: 1000,
            ..Default::default()
        },
        &ctx,
    )
    .unwrap();
    let t_qn = t.elapsed().as_secs_f64();
    let o = SolverOptions {
        max_iterations: baseline_iterations,
        ..Default::default()
    };
    let base = minimize_projected_gradient(p, x0, &o, &ctx).unwrap();
    println!(
        "{name}: quasi-Newton {} iterations, {} evaluations, cost {:.6e} -> {:.6e} ({:?}, {:.2} s)",
        qn.iterations, qn.evaluations, qn.start_cost, qn.cost, qn.termination, t_qn
    );
    // The cost both reach: the quasi-Newton optimum if the baseline gets there, else the
    // baseline's best, which the quasi-Newton history reaches earlier.
    match evaluations_to_reach(&base, qn.cost) {
        Some(e) => println!(
            "  projected gradient reaches it after {e} evaluations: {:.1}x the quasi-Newton's",
            e as f64 / qn.evaluations as f64
        ),
        None => {
            let qn_e = evaluations_to_reach(&qn, base.cost).unwrap_or(qn.evaluations);
            println!(
                "  projected gradient stops at {:.6e} after {} evaluations ({} iterations, {:?}); the quasi-Newton \
                 solver reaches that cost after {qn_e}: ratio > {:.1}x",
                base.cost,
                base.evaluations,
                base.iterations,
                base.termination,
                base.evaluations as f64 / qn_e as f64
            );
        }
    }
}

/// The engine problem without its checkpointed finite differences: every perturbed run starts
/// at t0 (the trait's default), the baseline of the restart-from-segment speed-up.
struct Restarting<'a>(&'a EngineProblem<'a>);

impl TransientProblem for Restarting<'_> {
    fn n(&self) -> usize {
        self.0.n()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        self.0.bounds()
    }
    fn cost(&self, q: &[f64]) -> f64 {
        self.0.cost(q)
    }
}

/// Cost values per second of one forward-difference gradient (n + 1 values) on a pool of
/// `threads`.
fn gradient_values_per_second(problem: &dyn TransientProblem, q: &[f64], threads: usize) -> f64 {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    pool.install(|| {
        let t = Instant::now();
        std::hint::black_box(gradient(problem, q, &forward(), &ctx).unwrap());
        (q.len() + 1) as f64 / t.elapsed().as_secs_f64()
    })
}

fn params(inputs: &[&str], gradient: Differences) -> OptimizeParams {
    OptimizeParams {
        inputs: Some(inputs.iter().map(|s| s.to_string()).collect()),
        gradient,
        ..OptimizeParams::default()
    }
}

/// Mean seconds of `f` over `reps` calls.
fn mean_seconds(reps: usize, mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    t.elapsed().as_secs_f64() / reps as f64
}

/// CPU time of the process so far [s] (user + system, all threads; Linux's /proc, in clock
/// ticks of 10 ms), or NaN elsewhere.
fn cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // the fields after the command name (which ends at the last ')')
            let rest = s.get(s.rfind(')')? + 2..)?.to_string();
            let f: Vec<&str> = rest.split_whitespace().collect();
            let ticks = |i: usize| f.get(i)?.parse::<f64>().ok();
            // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name
            Some((ticks(11)? + ticks(12)?) / 100.0)
        })
        .unwrap_or(f64::NAN)
}

/// The load average over the last minute (Linux's /proc), or NaN.
fn load() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// The job on the current pool with the default solver options: wall time and result.
fn job(spec: &OptimizeSpec, ctx: &Ctx) -> (f64, OptimizeResult) {
    job_with(spec, &SolverOptions::default(), ctx)
}

/// The job with `options`: wall time and result; prints the CPU time and the load.
fn job_with(spec: &OptimizeSpec, options: &SolverOptions, ctx: &Ctx) -> (f64, OptimizeResult) {
    let (t, cpu) = (Instant::now(), cpu_seconds());
    let r = optimize(spec, options, ctx).unwrap();
    let wall = t.elapsed().as_secs_f64();
    println!(
        "  (job: {wall:.2} s wall, {:.2} s CPU, load average {:.1})",
        cpu_seconds() - cpu,
        load()
    );
    (wall, r)
}

fn print_job(label: &str, wall: f64, one_eval: f64, threads: usize, r: &OptimizeResult) {
    println!(
        "  job, {label}: {:.2} s wall on {threads} threads = {:.0} single evaluations; {} iterations, {} cost \
         values, cost {:.5} -> {:.5} ({:.1} %), stages {:?}",
        wall,
        wall / one_eval,
        r.iterations,
        r.evaluations,
        r.reference_cost,
        r.optimized_cost,
        100.0 * r.optimized_cost / r.reference_cost,
        r.stages
            .iter()
            .map(|s| format!(
                "{}: {} it {:?}",
                s.grid.segments, s.result.iterations, s.result.termination
            ))
            .collect::<Vec<_>>(),
    );
    for (name, rows) in [("window", &r.totals), ("horizon", &r.totals_horizon)] {
        for row in rows.iter().skip(1) {
            let (a, p) = (row.totals, row.percent);
            println!(
                "    {name:<8} m_f {:.3} g ({:.1} %), m_NOx {:.4} g ({:.1} %), m_PM {:.3} mg ({:.1} %), E {:.2} kJ",
                a.m_f, p.m_f, a.m_nox, p.m_nox, a.m_pm, p.m_pm, a.e_mech
            );
        }
    }
}

/// Case 1 with `inputs` (default budget: grids 0.4 / 0.2 / 0.1 s, 100 iterations per grid):
/// one evaluation as the unit; the exact gradient's cost in evaluations beside the finite
/// differences' (restarting at t0 on 1 thread, the baseline; restarting at the segment on 1
/// thread and on all); the job with the exact gradient (the default) and with forward
/// differences (the previous default) in the same run, wall times, final costs and totals side
/// by side; with `single`, the exact job on 1 thread too (the same bits).
fn engine_case_1(inputs: &[&str], single: bool, thesis: &str) {
    let spec = params(inputs, Differences::Exact).resolve().unwrap();
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let case = EngineCase::new(&spec, EngineParams::light_duty(), &ctx).unwrap();
    let last = *spec.grids.last().unwrap();
    let par = Parametrisation::new(last, inputs.len());
    let names: Vec<_> = spec.inputs.iter().map(|i| i.0).collect();
    let q = par.sample(&|c, t| case.reference(names[c], t));
    let problem = EngineProblem {
        case: &case,
        inputs: spec.inputs.clone(),
        par,
        cancel: CancelFlag::new(),
    };
    let one_eval = mean_seconds(10, || {
        std::hint::black_box(problem.cost(&q));
    });
    let exact = mean_seconds(5, || {
        std::hint::black_box(problem.cost_gradient(&q, &CancelFlag::new()));
    });
    let one_tape = mean_seconds(5, || {
        std::hint::black_box(case.cost_gradient_one_tape(&names, &par, &q, &CancelFlag::new()));
    });
    let threads = rayon::current_num_threads();
    let plain = gradient_values_per_second(&Restarting(&problem), &q, 1);
    let restart1 = gradient_values_per_second(&problem, &q, 1);
    let restart_n = gradient_values_per_second(&problem, &q, threads);
    let n = par.n() as f64;
    println!(
        "engine case 1, {} ({} parameters at {} s; load average {:.1}): one evaluation (window 0.3-2.3 s and \
         the tail) {:.2} ms",
        inputs.join(", "),
        par.n(),
        (last.step() * 1e3).round() / 1e3,
        load(),
        one_eval * 1e3,
    );
    println!(
        "  gradient cost in equivalent evaluations (wall, same run): exact (reverse mode, the run split in two \
         halves on {threads} threads) {:.1} ms = {:.1} evaluations, on one tape (1 thread, the previous exact \
         gradient) {:.1} ms = {:.1} ({:.2}x); forward differences {:.1} restarting at t0 on 1 thread, {:.1} \
         restarting at the segment on 1 thread, {:.1} on {threads} threads: exact is {:.1}x faster than the \
         baseline, {:.1}x than FD on {threads} threads",
        exact * 1e3,
        exact / one_eval,
        one_tape * 1e3,
        one_tape / one_eval,
        one_tape / exact,
        (n + 1.0) / plain / one_eval,
        (n + 1.0) / restart1 / one_eval,
        (n + 1.0) / restart_n / one_eval,
        (n + 1.0) / plain / exact,
        (n + 1.0) / restart_n / exact,
    );
    println!(
        "  FD gradient, cost values/s: {plain:.0} restarting at t0 on 1 thread; {restart1:.0} restarting at the \
         segment ({:.2}x); {restart_n:.0} on {threads} threads ({:.2}x the 1-thread restart, {:.2}x the baseline)",
        restart1 / plain,
        restart_n / restart1,
        restart_n / plain
    );
    let (wall, r) = job(&spec, &ctx);
    print_job("exact gradient", wall, one_eval, threads, &r);
    // the previous rule: every grid converged to the final tolerance
    let full = SolverOptions {
        coarse_gradient_tolerance: 0.0,
        ..SolverOptions::default()
    };
    let (wall_full, r_full) = job_with(&spec, &full, &ctx);
    print_job(
        "exact gradient, coarse grids converged fully (the previous rule)",
        wall_full,
        one_eval,
        threads,
        &r_full,
    );
    let fd_spec = params(inputs, Differences::Forward).resolve().unwrap();
    let (wall_fd, r_fd) = job(&fd_spec, &ctx);
    print_job(
        "forward differences (baseline)",
        wall_fd,
        one_eval,
        threads,
        &r_fd,
    );
    let pct = |a: f64, b: f64| 100.0 * (a / b - 1.0);
    let (e, f) = (r.totals[1].totals, r_fd.totals[1].totals);
    let g = r_full.totals[1].totals;
    println!(
        "  coarse tolerance vs the previous rule: {:.2}x faster ({} vs {} iterations); final cost {:.6} vs {:.6} \
         ({:+.3} %); window totals m_f {:+.2} %, NOx {:+.2} %, PM {:+.2} %",
        wall_full / wall,
        r.iterations,
        r_full.iterations,
        r.optimized_cost,
        r_full.optimized_cost,
        pct(r.optimized_cost, r_full.optimized_cost),
        pct(e.m_f, g.m_f),
        pct(e.m_nox, g.m_nox),
        pct(e.m_pm, g.m_pm),
    );
    println!(
        "  exact vs FD: {:.2}x faster; final cost {:+.3} %; window totals m_f {:+.2} %, NOx {:+.2} %, PM {:+.2} %, \
         E_mech {:+.2} %",
        wall_fd / wall,
        pct(r.optimized_cost, r_fd.optimized_cost),
        pct(e.m_f, f.m_f),
        pct(e.m_nox, f.m_nox),
        pct(e.m_pm, f.m_pm),
        pct(e.e_mech, f.e_mech),
    );
    if single {
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let (wall1, r1) = one.install(|| job(&spec, &ctx));
        assert_eq!(r1.q, r.q, "same result on 1 thread");
        println!(
            "  the exact job on 1 thread: {wall1:.2} s, the same bits; {threads} threads are {:.2}x faster",
            wall1 / wall
        );
    }
    println!("  thesis Table 7.5: {thesis}");
}

/// The window's end: per case (load step and load drop with their default inputs, the load drop
/// with u_soi alone) the default job with the thesis's window cost alone (tail 0) and with the
/// default tail, in the same run: wall time, final cost, window and horizon totals as % of
/// the reference. `cargo bench -p calib-worker --bench optimize -- window_end` runs only this.
fn window_end() {
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    for (case, inputs) in [
        (Case::LoadStep, None),
        (Case::LoadDrop, None),
        (Case::LoadDrop, Some(vec!["u_soi".to_string()])),
    ] {
        for tail in [0.0, OptimizeParams::default().tail] {
            let spec = OptimizeParams {
                case,
                inputs: inputs.clone(),
                tail,
                ..OptimizeParams::default()
            }
            .resolve()
            .unwrap();
            let (wall, r) = job(&spec, &ctx);
            let pct = |rows: &[TotalsRow]| {
                let p = rows[1].percent;
                format!(
                    "m_f {:.1} %, NOx {:.1} %, PM {:.1} %",
                    p.m_f, p.m_nox, p.m_pm
                )
            };
            println!(
                "window end, {case:?} {}, tail {tail} s: {wall:.1} s wall, {} evaluations, start {:.5} (reference {:.5}) \
                 -> cost {:.5}; window {}; horizon {}",
                r.inputs.join(", "),
                r.evaluations,
                r.stages[0].result.start_cost,
                r.reference_cost,
                r.optimized_cost,
                pct(&r.totals),
                pct(&r.totals_horizon)
            );
        }
    }
}

fn main() {
    window_end();
    if std::env::args().any(|a| a == "window_end") {
        return;
    }
    engine_case_1(
        &["u_soi", "p_f", "u_vtg", "u_egr"],
        true,
        "all four inputs: m_f 100 %, NOx 113 %, PM 36 %",
    );
    engine_case_1(
        &["u_vtg", "u_egr"],
        false,
        "u_vtg, u_egr: m_f 96 %, NOx 121 %, PM 39 %",
    );
    let threads = rayon::current_num_threads();
    let heavy = toy(70e-6);
    let x = start(&heavy);
    let t = Instant::now();
    let c = heavy.cost(&x);
    println!(
        "toy load step, 80 parameters, dt 70 us: one evaluation {:.2} ms (cost {c:.4} g)",
        t.elapsed().as_secs_f64() * 1e3
    );
    let one = gradient_rate(&heavy, 1, 3);
    let all = gradient_rate(&heavy, threads, 3);
    println!(
        "FD gradient (81 evaluations): {one:.0} evaluations/s on 1 thread, {all:.0} on {threads}: {:.2}x",
        all / one
    );
    println!(
        "  => one forward-difference gradient of 80 parameters takes {:.2} s on {threads} threads",
        81.0 / all
    );
    // The same problem at a coarse step converges in about as many evaluations; at this
    // evaluation cost that is the wall time of case 1 with all four inputs at 100 ms.
    let light = toy(2e-3);
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let r = minimize(&light, &start(&light), &forward(), &ctx).unwrap();
    println!(
        "  => converging (80 parameters, {} evaluations) at {:.1} ms each: about {:.0} s on {threads} threads",
        r.evaluations,
        1e3 / one,
        r.evaluations as f64 / all
    );

    compare(
        "separable, 80 variables",
        &Separable::new(80),
        &[0.0; 80],
        3000,
    );
    compare(
        "toy load step, 80 parameters, dt 2 ms",
        &light,
        &start(&light),
        300,
    );
}
