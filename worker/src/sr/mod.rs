//! `sr`: symbolic regression with calibrated parameters (thesis 4.2, 5.5; Table 4.2,
//! eqs. (4.5)-(4.8), (5.14)-(5.19), Table 5.4).
//!
//! A population of expression trees over the functions of the spec (default plus, times,
//! protected divide (4.5), exp, power (4.6)) and the terminals input columns, random constants
//! and parameters k1..k8 is evolved by subtree crossover, point mutation and tree mutation with
//! elitism ([`gp`]); with `weighted_variables` new trees carry weighted variables `k * x`
//! ([`tree`]). Every tree's parameters are calibrated separately for every dataset by a
//! local search ([`local_search`]: Levenberg-Marquardt on the exact reverse-mode Jacobian by
//! default, or the thesis's Nelder-Mead), and its fitness is the sum of the datasets' MSEs
//! (thesis Sec. 5.5): one structure, parameters per dataset. The interpreter ([`eval`]) evaluates postfix
//! trees ([`expr`]) over chunks of rows with vectorisable exp/log ([`crate::fastmath`]).
//!
//! After the search, the best tree of every size is simplified ([`simplify`]), scored on the
//! validation rows, and the Pareto front of validation error against size is formed (size:
//! nodes, with a weighted variable `k * x` counted as one, [`expr::Expr::complexity`]); the
//! reported formula is the smallest front member within `selection_standard_errors` standard
//! errors of the best validation fitness (the one-standard-error rule, from the paired
//! squared residuals) or within `selection_tolerance` of it, whichever is wider. Before the
//! choice every front member is refitted from several starts (structured exponent starts 0,
//! +-1, +-0.5, 2, seeded random ones) and pruned of near-neutral parts (an exponent ~0 or near a
//! half integer, a tiny term, a factor ~1, a column raised to ~0) and then of columns it may
//! not need (each column in turn replaced by its mean, [`refine::column_ablations`]), each
//! pruning kept if its validation error stays within the same margin of the formula it came
//! from, or if Schwarz's criterion (BIC) on the training rows prefers it ([`refine`]); if the
//! chosen formula has such a pruning, the pruned one is reported. Formulas come as text
//! (parsed back by [`format::parse`]), LaTeX and a sympy string ([`format`]).
//!
//! Training and validation rows: per dataset, `split` = `random` (seeded, `train_fraction` of
//! the rows train), `ordered` (the first `train_fraction` of the rows train: chronological data)
//! or `{"column": name}` (rows where that column is non-zero validate: e.g. train 2011-2012 and
//! validate 2013 in one table). Refit mode (`formula`) fits a given formula's parameters on the
//! datasets, e.g. another engine's (portability, Fig. 5.9 uses the parameters of one engine on
//! the other: evaluate with [`predict`]). `train_fractions` adds the sweep of Fig. 5.6.
//! `folds` = k replaces the one validation split by k-fold cross-validation of the formula's
//! size: one search per fold and one on all rows ([`folds`]; [`job`] dispatches).
//!
//! Real data ([`interval`], [`run`]): columns whose largest magnitude is outside [0.1, 10] are
//! divided by a power of ten for the search (the thesis's constants and parameter starts in
//! [-1, 1] then fit any units), and the found trees are written back in the data's units.
//! Trees with a pole, a sign change of a log/pow/sqrt base, an overflow or values of insane
//! magnitude anywhere in the box of the inputs' observed ranges (widened by `validity_margin`)
//! are penalised in the search and never reported; each dataset's box is in the result. `test_fraction` holds rows out of
//! everything and reports them separately.
//!
//! Determinism: same params and seed give the same bits on any number of threads. A
//! `time_limit_s` is the exception: where the search stops depends on the machine's speed.

pub mod eval;
pub mod expr;

pub mod folds;
pub mod format;
pub mod gp;
pub mod interval;
pub mod job;
pub mod local_search;
pub mod params;
pub mod refine;
pub mod run;
pub mod simplify;
pub mod tree;

pub use job::Sr;
pub use local_search::Method;
pub use params::{Split, SrParams};
pub use run::{SrResult, predict};
