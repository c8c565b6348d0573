"""Gradient-boosted trees for `cargo bench --bench sr_real` (scikit-learn from PyPI).

  baselines.py gbt DIR NAME SEED   fits sklearn's GradientBoostingRegressor (defaults: 100 trees of
                                   depth 3, learning rate 0.1) on DIR/NAME_fit.csv and prints one
                                   JSON object: wall and CPU time, MSE/MAE/R2 on DIR/NAME_test.csv.

Files: header line, inputs first, target last.
"""

import json
import sys
import time

import numpy as np
from sklearn.ensemble import GradientBoostingRegressor


def load(path):
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return data[:, :-1], data[:, -1]


def metrics(y, f):
    r = y - f
    sst = float(np.sum((y - y.mean()) ** 2))
    return {
        "mse": float(np.mean(r * r)),
        "mae": float(np.mean(np.abs(r))),
        "r2": float(1.0 - np.sum(r * r) / sst) if sst > 0 else float("nan"),
    }


def gbt(directory, name, seed):
    x, y = load(f"{directory}/{name}_fit.csv")
    xt, yt = load(f"{directory}/{name}_test.csv")
    reg = GradientBoostingRegressor(random_state=seed)
    t, cpu = time.perf_counter(), time.process_time()
    reg.fit(x, y)
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    out = {"wall_s": wall, "cpu_s": cpu, "test": metrics(yt, reg.predict(xt))}
    print(json.dumps(out))


if __name__ == "__main__":
    if sys.argv[1] == "gbt":
        gbt(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        sys.exit(f"unknown mode {sys.argv[1]}")
