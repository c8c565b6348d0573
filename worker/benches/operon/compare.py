"""Operon side of `cargo bench --bench sr_operon` (our script; Operon itself is pyoperon 0.6.2).

`pip install pyoperon==0.6.2` brings a prebuilt wheel plus numpy, scipy, pandas, scikit-learn,
joblib, threadpoolctl, narwhals and cloudpickle; nothing in CI needs it.

The Rust bench writes the data and runs this script as a child process; it prints one JSON
object on stdout.

  compare.py sr DIR PROBLEM key=value...   Operon's SymbolicRegressor on DIR/PROBLEM_{train,val,test}.csv
                                           (inputs first, target last; header line), JSON with wall
                                           time, evaluation counts and MSE/R2/MAE per split.
                                           With round=N also the model with its numbers rounded
                                           to N significant digits: predictions on the test
                                           rows and the columns it reads (needs sympy).
  compare.py interp DIR                    Operon's EvaluateTrees on the trees of DIR/trees.txt
                                           (one infix tree per line) over DIR/rows.csv: node
                                           evaluations per second (float32: pyoperon evaluates in
                                           float32 only).
"""

import json
import sys
import time

import numpy as np
import pyoperon as op
from pyoperon.sklearn import SymbolicRegressor


def load(path):
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, data[:, :-1], data[:, -1]


def metrics(y, f):
    r = y - f
    mse = float(np.mean(r * r))
    sst = float(np.sum((y - y.mean()) ** 2))
    return {
        "rows": int(len(y)),
        "mse": mse,
        "mae": float(np.mean(np.abs(r))),
        "r2": float(1.0 - np.sum(r * r) / sst) if sst > 0 else float("nan"),
        "bias": float(np.mean(f) - np.mean(y)),
        "corr2": float(np.corrcoef(y, f)[0, 1] ** 2),
    }


def sr(directory, problem, settings):
    header, x_train, y_train = load(f"{directory}/{problem}_train.csv")
    splits = {"train": (x_train, y_train)}
    for name in ("val", "test"):
        try:
            _, x, y = load(f"{directory}/{problem}_{name}.csv")
            splits[name] = (x, y)
        except FileNotFoundError:
            pass
    reg = SymbolicRegressor(
        allowed_symbols=settings["symbols"] + ",constant,variable",
        population_size=int(settings["population"]),
        generations=int(settings["generations"]),
        max_length=int(settings["max_length"]),
        # Operon's initial trees: lengths uniform up to this; depth limit as ours.
        initialization_max_length=int(settings["max_length"]),
        max_depth=int(settings.get("max_depth", 10)),
        optimizer="lm",
        optimizer_iterations=int(settings["iterations"]),
        # Generations bind, not Operon's evaluation budget.
        max_evaluations=10**12,
        offspring_generator=settings.get("generator", "basic"),
        objectives=settings.get("objectives", "r2").split("+"),
        tournament_size=int(settings.get("tournament_size", 5)),
        n_threads=int(settings["threads"]),
        random_state=int(settings["seed"]),
    )
    t, cpu = time.perf_counter(), time.process_time()
    reg.fit(x_train, y_train)
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    out = {
        "wall_s": wall,
        # CPU time of all of the process's threads during the fit.
        "cpu_s": cpu,
        "model": reg.get_model_string(reg.model_, 6, names=header[:-1]),
        "length": int(reg.stats_["model_length"]),
        "generations": int(reg.stats_["generations"]),
        "evaluations": int(reg.stats_["evaluation_count"]),
        "residual_evaluations": int(reg.stats_["residual_evaluations"]),
        "jacobian_evaluations": int(reg.stats_["jacobian_evaluations"]),
    }
    for name, (x, y) in splits.items():
        f = reg.predict(x).astype(np.float64)
        out[name] = metrics(y, f)
    if "round" in settings and "test" in splits:
        out["rounded"] = rounded(reg, header[:-1], splits["test"][0], int(settings["round"]))
    print(json.dumps(out))


def rounded(reg, names, x, digits):
    """The model with every number rounded to `digits` significant digits (sympy), its
    predictions on `x` and the columns it still reads (a term whose factor rounds to 0 goes)."""
    import sympy

    text = reg.get_model_string(reg.model_, 12, names=names).replace("^", "**")
    symbols = {n: sympy.Symbol(n) for n in names}
    e = sympy.sympify(text, locals={**symbols, "abs": sympy.Abs, "exp": sympy.exp,
                                    "log": sympy.log, "sqrt": sympy.sqrt})
    e = e.xreplace({a: sympy.Float(float(f"{float(a):.{digits - 1}e}")) for a in e.atoms(sympy.Float)})
    e = sympy.sympify(str(e), locals=symbols)
    used = sorted(str(v) for v in e.free_symbols)
    f = sympy.lambdify([symbols[n] for n in names], e, "numpy")
    pred = np.broadcast_to(np.asarray(f(*[x[:, i] for i in range(len(names))]), dtype=np.float64),
                           (x.shape[0],))
    return {"model": str(e), "variables": used, "predicted": [float(v) for v in pred]}


def interp(directory):
    header, x, _ = load(f"{directory}/rows.csv")
    ds = op.Dataset(np.asfortranarray(x))
    hashes = {v.Name: v.Hash for v in ds.Variables}
    names = {f"X{i + 1}": hashes[f"X{i + 1}"] for i in range(x.shape[1])}
    trees = []
    with open(f"{directory}/trees.txt") as f:
        for line in f:
            try:
                # Operon's tokenizer needs blanks around ^.
                trees.append(op.InfixParser.Parse(line.strip().replace("^", " ^ "), names))
            except RuntimeError as e:
                sys.exit(f"Operon cannot parse {line.strip()!r}: {e}")
    rows = ds.Rows
    rng = op.Range(0, rows)
    nodes = sum(t.Length for t in trees)
    result = np.zeros((len(trees), rows), dtype=np.float32)
    best = 0.0
    # Best of several rounds: the machine is shared (as the Rust side does).
    for _ in range(5):
        t = time.perf_counter()
        reps = 4
        for _ in range(reps):
            op.EvaluateTrees(trees, ds, rng, result, 1)
        best = max(best, nodes * rows * reps / (time.perf_counter() - t))
    # One value to cross-check that both sides evaluate the same trees.
    print(json.dumps({
        "trees": len(trees),
        "nodes": int(nodes),
        "rows": int(rows),
        "node_evals_per_s": best,
        "first_values": [float(v) for v in result[0, :3]],
        "dtype": "float32",
    }))


if __name__ == "__main__":
    if sys.argv[1] == "sr":
        sr(sys.argv[2], sys.argv[3], dict(a.split("=", 1) for a in sys.argv[4:]))
    elif sys.argv[1] == "interp":
        interp(sys.argv[2])
    else:
        sys.exit(f"unknown mode {sys.argv[1]}")
