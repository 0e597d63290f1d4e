"""Does an IPOPT solve in a Python thread starve the other threads (the stream thread)?
Not a test. A 5 ms sleep-ticker thread runs while the main thread sleeps (idle) or runs a
CasADi/IPOPT solve of a 3000-variable problem (~3 s); prints ticks per second and the
gap percentiles. Used for the choice of a worker process for walk steps
(service/walk_steps.py, docs/WALKING.md).

    .venv/bin/python benchmarks/bench_gil_ipopt.py
"""
import threading
import time

import casadi as ca
import numpy as np

n=3000
x=ca.SX.sym("x",n)
f=ca.sumsqr(1-x[:-1])+100*ca.sumsqr(x[1:]-x[:-1]**2)
S=ca.nlpsol("s","ipopt",{"x":x,"f":f,"g":ca.sin(x[:200])},{"ipopt":{"print_level":0,"sb":"yes","max_iter":200},"print_time":False})
def run(work):
    gaps=[]; stop=[False]
    def tick():
        last=time.monotonic()
        while not stop[0]:
            time.sleep(0.005); now=time.monotonic(); gaps.append(now-last); last=now
    th=threading.Thread(target=tick); th.start()
    t=time.monotonic(); work(); dur=time.monotonic()-t
    stop[0]=True; th.join(); g=np.array(gaps)*1e3
    return dur, len(g), np.percentile(g,99), g.max()
for name, work in (("idle", lambda: time.sleep(3.0)), ("ipopt in a thread", lambda: S(x0=np.full(n,-1.0),lbg=-1,ubg=1)), ("idle", lambda: time.sleep(3.0))):
    dur,n_t,p99,mx=run(work); print(f"{name}: {dur:.2f} s, {n_t} ticks ({n_t/dur:.0f}/s), gap p99 {p99:.1f} ms, max {mx:.1f} ms")
