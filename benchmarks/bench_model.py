"""Evaluation cost of the inverse dynamics and their Jacobians (issue 3).

Not a test: prints the median wall time of one call over many, on this machine.
Run: .venv/bin/python benchmarks/bench_model.py
"""
import platform
import time

import casadi as ca
import numpy as np

from bipgait_ros.model.dynamics import SS_COORDS, BipedDynamics
from bipgait_ros.model.robot import load_robot


def median_call_time(f, args, repeats=2000):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def jacobian_function(f):
    n = f.size1_in(0)
    x = ca.SX.sym("x", 3 * n)
    out = ca.vertcat(*[ca.vec(o) for o in f.call([x[:n], x[n:2 * n], x[2 * n:]])])
    return ca.Function(f.name() + "_jacobian", [x], [ca.jacobian(out, x)]), n


def main():
    t0 = time.perf_counter()
    dyn = BipedDynamics(load_robot())
    build = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    q = np.array([0, 0.85, np.pi / 2, -1.4, -1.7, 0.1, -1.8, -1.9, -0.2]) + 0.05 * rng.standard_normal(9)
    dq, ddq = rng.standard_normal(9), rng.standard_normal(9)
    idx = list(SS_COORDS)
    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}, casadi {ca.__version__}")
    print(f"model build (symbolic, once): {build * 1e3:.1f} ms")
    cases = {
        "ds_pinv": (q, dq, ddq),
        "ds_torque_optimal": (q, dq, ddq),
        "ss_reduced": (q[idx], dq[idx], ddq[idx]),
    }
    for name, args in cases.items():
        f = getattr(dyn, name)
        jac, _ = jacobian_function(f)
        x = np.concatenate(args)
        t_eval = median_call_time(f, args)
        t_jac = median_call_time(jac, (x,))
        print(f"{name:18s} eval {t_eval * 1e6:7.1f} us   jacobian {t_jac * 1e6:7.1f} us   "
              f"({f.n_nodes()} SX nodes)")


if __name__ == "__main__":
    main()
