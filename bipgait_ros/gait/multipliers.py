"""IPOPT's multipliers carried from an optimum of one kind of step to another kind's NLP.

A transition starts from gait A's step (steps.py): at that guess most of its rows are
the cycle's own path constraints at the same instants, so the cycle optimum's
multipliers are a primal-dual start for the step, where the guess alone had none and
IPOPT (or the condensed method) began from the cold settings. Over the 28
transitions between neighbouring atlas speeds, from A's step, the condensed method's
median went from 50.5 to 28.5 iterations and from 0.71 to 0.39 s, IPOPT's from 1.14 to
0.73 s (with the single support moved towards B's as well, steps.py: 0.33 s;
docs/WALKING.md, "A transition's start"). Stop steps gained nothing and keep their cold start.

Rows are matched by what they are (``GaitNLP.row_identities``): a path
constraint by the instant (phase and normalised time) and the outputs it reads, a row
of the direct part by its place in a run of its family of the same length. Rows with no
counterpart (the junctions, a non-periodic double support's checks near its ends, a
stop step's last double support) start at zero.
"""
from __future__ import annotations

import numpy as np

from bipgait_ros.gait.nlp import GaitNLP
from bipgait_ros.gait.transitions import X_I, X_M


def carried_multipliers(src: GaitNLP, dst: GaitNLP, lam_x, lam_g) -> tuple[np.ndarray, np.ndarray]:
    """(lam_x, lam_g) for the NLP ``dst`` from the multipliers of an optimum of ``src``
    (another kind of step, as a rule of the same robot and options: where the
    instants differ, fewer rows match)."""
    where = {identity: row for row, identity in enumerate(src.row_identities)}
    rows = [(row, where.get(identity)) for row, identity in enumerate(dst.row_identities)]
    matched = np.array([(row, s) for row, s in rows if s is not None], dtype=int).reshape(-1, 2)
    lam_g_out = np.zeros(len(dst.lbg))
    lam_g_out[matched[:, 0]] = np.asarray(lam_g, dtype=float)[matched[:, 1]]

    lam_x = np.asarray(lam_x, dtype=float)
    lam_x_out = np.zeros(dst.n_z)
    source_core = dict(src.slices)
    if "x_b" in source_core:  # a cycle's transition postures hold those of (m) and (i)
        x_b = np.arange(source_core["x_b"].start, source_core["x_b"].stop)
        source_core |= {"x_m": x_b[list(X_M)], "x_i": x_b[list(X_I)]}
    for name, sl in dst.slices.items():
        if name in source_core and lam_x[source_core[name]].size == sl.stop - sl.start:
            lam_x_out[sl] = lam_x[source_core[name]]
    for key in dst.phase_keys:  # control points of the phases both have
        if key in src.lifted and src.lifted[key]["control_map"].shape == dst.lifted[key]["control_map"].shape:
            lam_x_out[dst.lifted[key]["control"]] = lam_x[src.lifted[key]["control"]]
    return lam_x_out, lam_g_out
