"""Exact derivatives of the step NLP assembled from per-instant blocks (issue 6's speed).

The constraints g and the criterion f of :class:`~bipgait_ros.gait.nlp.GaitNLP` are
linear in the instants' outputs O_i = instant(a_i) for a given z
(``GaitNLP.assemble``), and each instant's argument a_i = (its spline values, T, the
step lengths) is affine in z: vec(a) = S(p) z + b(p), with p the NLP parameter (a
cycle's speed, whose l_s = V T puts it in S; a bounded step's boundary, whose given step
lengths are b). With E = dg/dO and e = df/dO (constant matrices),
J_i = d instant / da at a_i and mu = E^T lam_g + lam_f e^T the instants' multipliers:

    grad f  = df/dz + S^T blkdiag(J_i)^T e^T   (only the rows of J_i that e weighs: the cost density)
    jac g   = dg/dz + (E blkdiag(J_i)) S        (E first: it reads 40 % of the instants' rows)
    hess L  = S^T blkdiag(hess_a(mu_i . instant)(a_i)) S + hess_z(lam_f f + lam_g . g)|O

(the last term holds the curvature of the transition postures, eqs. 36-50, in x_B).
These are the same exact derivatives CasADi would generate for the whole SX graph,
but the per-instant Jacobian and Hessian (17 or 20 arguments) are small functions,
compiled to C once with the system's C compiler and kept in a cache named after the
hash of the generated source; without a compiler they run in CasADi's virtual machine.
f and g themselves come from compiled value blocks (the instants' outputs alone).
Compiled, a Lagrangian Hessian costs a few milliseconds instead of ~40 ms, and the set-up
skips generating the NLP-wide SX Hessian.
"""
from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from bipgait_ros.gait.nlp import GaitNLP

COMPILE_FLAGS = ("-O1", "-shared", "-fPIC")
"""-O1: compiling the double-support Hessian block takes ~15 s; -O2 gains little on
straight-line code and doubles that."""


def default_compile_dir() -> Path:
    """$BIPGAIT_COMPILE_DIR, else $XDG_CACHE_HOME/bipgait_ros/compiled (~/.cache/...)."""
    explicit = os.environ.get("BIPGAIT_COMPILE_DIR")
    if explicit:
        return Path(explicit)
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(cache) / "bipgait_ros" / "compiled"


def compile_functions(functions: list[ca.Function], directory: Path | None = None):
    """The functions compiled to C and loaded back, or None if no compiler worked.
    A loaded function's derivatives are those compiled beside it under CasADi's names
    (``adj1_<name>``: its reverse mode); it has no others.

    The shared object is named after the SHA-256 of the generated source, so a changed
    model, option or CasADi version compiles anew; it is written under a temporary name
    and renamed, so concurrent processes never load a half-written file.
    """
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if compiler is None:
        return None
    generator = ca.CodeGenerator("bipgait_blocks.c")
    for f in functions:
        generator.add(f)
    source = generator.dump()
    digest = hashlib.sha256((source + " ".join(COMPILE_FLAGS)).encode()).hexdigest()[:20]
    directory = Path(directory or default_compile_dir())
    library = directory / f"blocks_{digest}.so"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        # one compiler run per library, however many processes start at once
        with open(directory / f"blocks_{digest}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not library.exists():
                with tempfile.TemporaryDirectory(dir=directory) as tmp:
                    c_file = Path(tmp) / "blocks.c"
                    c_file.write_text(source)
                    built = Path(tmp) / "blocks.so"
                    subprocess.run([compiler, *COMPILE_FLAGS, str(c_file), "-o", str(built), "-lm"],
                                   check=True, capture_output=True, timeout=600)
                    os.replace(built, library)
    except (OSError, subprocess.SubprocessError):
        return None
    return [ca.external(f.name(), str(library)) for f in functions]


class StructuredDerivatives:
    """grad_f, jac_g and hess_lag of a GaitNLP in the signatures ``nlpsol`` takes."""

    def __init__(self, nlp: GaitNLP, compile_dir: Path | None = None, compile: bool = True):
        z, p = ca.SX.sym("z", nlp.n_z), ca.SX.sym("p", nlp.n_p)
        keys = nlp.phase_keys
        models = [nlp.phase_model[key] for key in keys]
        e, big_e = nlp.output_coefficients

        args = nlp.instant_arguments(z, p)
        stacked = ca.vertcat(*[ca.vec(args[key]) for key in keys])
        selection = ca.jacobian(stacked, z)
        if ca.depends_on(selection, z):
            raise ValueError("the instants' arguments must be affine in z")
        # vec(a) = S(p) z + b(p): S depends on the speed in a cycle (l_s = V T), b holds
        # a bounded step's given step lengths
        affine = ca.Function("instant_map", [p], [selection, ca.substitute(stacked, z, ca.DM.zeros(nlp.n_z))])

        # The part not through the instants' outputs (lifting, dense joint bounds, eq. 52).
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", big_e.size1())
        zeros = [ca.DM.zeros(nlp.instant[m].size1_out(0), nlp.lifted[key]["n"]) for key, m in zip(keys, models)]
        f0, g0 = nlp.assemble(z, p, *zeros)
        rest = ca.Function("rest", [z, p], [f0, ca.gradient(f0, z), g0, ca.jacobian(g0, z)])
        rest_f = ca.Function("rest_f", [z, p], [f0])
        rest_hessian = ca.Function("rest_hessian", [z, p, lam_f, lam_g],
                                   [ca.hessian(lam_f * f0 + ca.dot(lam_g, g0), z)[0]])

        # the instants' output rows the criterion uses (the cost density, eq. 59)
        criterion_rows = {model: set() for model in models}
        out_row = 0
        for key, model in zip(keys, models):
            n, n_out = nlp.lifted[key]["n"], nlp.instant[model].size1_out(0)
            weights = np.array(ca.densify(e[0, out_row:out_row + n * n_out])).reshape(n, n_out)
            criterion_rows[model] |= set(np.flatnonzero(np.any(weights != 0.0, axis=0)).tolist())
            out_row += n * n_out
        criterion_rows = {model: sorted(rows) for model, rows in criterion_rows.items()}

        blocks, light = [], []
        for model in dict.fromkeys(models):  # the blocks of each phase model
            instant = nlp.instant[model]
            a = ca.SX.sym("a", instant.size1_in(0))
            o = instant(a)
            mu = ca.SX.sym("mu", o.numel())
            o_f = o[criterion_rows[model]]
            blocks += [ca.Function("jac_" + model, [a], [o, ca.jacobian(o, a)]),
                       ca.Function("hes_" + model, [a, mu], [ca.hessian(ca.dot(mu, o), a)[0]])]
            # the outputs alone (f and g), and the criterion's rows with their Jacobian
            # (grad f): a fraction of the full Jacobian's work
            values = ca.Function("val_" + model, [a], [o])
            # with its reverse mode, which nlpsol asks for (nlp_grad)
            light += [values, values.reverse(1), ca.Function("crit_" + model, [a], [o_f, ca.jacobian(o_f, a)])]
        # two libraries: the Hessian blocks take ~15 s to compile, the light ones a second
        built = compile_functions(blocks, compile_dir) if compile else None
        built_light = compile_functions(light, compile_dir) if built else None
        self.compiled = built is not None and built_light is not None
        if compile and not self.compiled:
            logging.getLogger(__name__).warning(
                "could not compile the derivative blocks (no C compiler, or %s not writable): "
                "they run in CasADi's virtual machine, several times slower", compile_dir or default_compile_dir())
        blocks = dict(zip([b.name() for b in blocks + light],
                          (built + built_light) if self.compiled else blocks + light))
        # the instants' outputs, compiled (GaitNLP.use_compiled_instants); none in the VM
        self.value_blocks = {model: blocks["val_" + model] for model in dict.fromkeys(models)} if self.compiled else {}

        x, pm = ca.MX.sym("x", nlp.n_z), ca.MX.sym("p", nlp.n_p)
        mf, mg = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", big_e.size1())
        f0, gf0, g0, jg0 = rest(x, pm)
        s, offset = affine(pm)
        hess = rest_hessian(x, pm, mf, mg)
        o_parts, v_parts, j_blocks, arg_row, out_row = [], [], [], 0, 0
        # f twice: beside its gradient from the criterion blocks, alone from the value blocks
        f_val, grad, f_alone = f0, gf0, rest_f(x, pm)
        for key, model in zip(keys, models):  # per phase: its rows of S (arguments) and columns of E (outputs)
            n, n_a, n_out = nlp.lifted[key]["n"], nlp.instant[model].size1_in(0), nlp.instant[model].size1_out(0)
            rows = slice(arg_row, arg_row + n * n_a)
            s_ph = s[rows, :]
            cols = list(range(out_row, out_row + n * n_out))
            e_f = ca.MX(e[0, [out_row + i * n_out + r for i in range(n) for r in criterion_rows[model]]])
            arg_row, out_row = arg_row + n * n_a, out_row + n * n_out
            a_ph = ca.reshape(ca.mtimes(s_ph, x) + offset[rows], n_a, n)
            out, jac = blocks["jac_" + model].map(n)(a_ph)
            o_parts.append(ca.vec(out))
            values = blocks["val_" + model].map(n)(a_ph)
            v_parts.append(ca.vec(values))
            f_alone = f_alone + ca.mtimes(e_f, ca.vec(values[criterion_rows[model], :]))
            j_blocks += ca.horzsplit(jac, n_a)
            out_f, jac_f = blocks["crit_" + model].map(n)(a_ph)
            f_val = f_val + ca.mtimes(e_f, ca.vec(out_f))
            grad = grad + ca.mtimes(s_ph.T, ca.mtimes(ca.diagcat(*ca.horzsplit(jac_f, n_a)).T, e_f.T))
            mu_ph = ca.mtimes(ca.MX(big_e[:, cols].T), mg) + mf * ca.MX(e[:, cols].T)  # the instants' multipliers
            h_blocks = blocks["hes_" + model].map(n)(a_ph, ca.reshape(mu_ph, n_out, n))
            hess = hess + ca.mtimes(s_ph.T, ca.mtimes(ca.diagcat(*ca.horzsplit(h_blocks, n_a)), s_ph))
        # jac g = dg/dz + (E blkdiag(J_i)) S: E first, as it keeps 40 % of the instants'
        # output rows (a screened NLP 10 %), 2-3x cheaper than forming blkdiag(J_i) S
        o_val, j_diag = ca.vertcat(*o_parts), ca.diagcat(*j_blocks)
        # what restricted() selects rows of
        self._x, self._p, self._big_e = x, pm, big_e
        # f and g from the value blocks, never inlined: nlpsol differentiates each screened
        # NLP's (f, g) for its nlp_grad, ~14 ms through an inlined graph of the blocks, per
        # set of rows, 0.2 ms through calls of f's and g's derivatives built once
        self.f = ca.Function("nlp_f", [x, pm], [f_alone], ["x", "p"], ["f"], {"never_inline": True})
        self.g = ca.Function("nlp_g", [x, pm], [g0 + ca.mtimes(ca.MX(big_e), ca.vertcat(*v_parts))], ["x", "p"], ["g"],
                             {"never_inline": True})
        self._jac_parts = (g0, jg0, o_val, j_diag, s)
        self.grad_f = ca.Function("nlp_grad_f", [x, pm], [f_val, grad], ["x", "p"], ["f", "grad_f_x"])
        self.jac_g = self._jac_g(slice(None))
        self.hess_lag = ca.Function("nlp_hess_l", [x, pm, mf, mg], [ca.triu(hess)],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])

    def nlpsol_options(self) -> dict:
        """The derivative options of ``ca.nlpsol`` that make IPOPT use these functions."""
        return {"grad_f": self.grad_f, "jac_g": self.jac_g, "hess_lag": self.hess_lag}

    def restricted(self, rows=None) -> tuple[ca.Function, dict]:
        """The NLP with only the constraint ``rows`` of g (constraint screening, SOLVER.md;
        None: all of them) for ``ca.nlpsol``: its (f, g) function (from the compiled value
        blocks) and the derivative options.

        Built by selecting rows of g = g0 + E O and of its Jacobian (only those rows'
        share of the products is computed) and scattering multipliers (the Hessian's),
        so building one costs milliseconds.
        """
        x, p = self._x, self._p
        if rows is None:
            nlp = ca.Function("nlp", [x, p], [self.f(x, p), self.g(x, p)], ["x", "p"], ["f", "g"])
            return nlp, self.nlpsol_options()
        rows = [int(r) for r in rows]
        n_g, n_r = self.jac_g.size1_out(0), len(rows)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_r)
        scatter = ca.DM(ca.Sparsity.triplet(n_g, n_r, rows, list(range(n_r))), 1.0)
        nlp = ca.Function("nlp", [x, p], [self.f(x, p), self.g(x, p)[rows]], ["x", "p"], ["f", "g"])
        jac_g = self._jac_g(rows)
        hess_lag = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g],
                               [self.hess_lag(x, p, lam_f, ca.mtimes(scatter, lam_g))],
                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        return nlp, {"grad_f": self.grad_f, "jac_g": jac_g, "hess_lag": hess_lag}

    def _jac_g(self, rows) -> ca.Function:
        """x, p -> (the ``rows`` of g, their Jacobian): g0 + E O and dg0/dz + (E blkdiag J_i) S
        with only those rows of E."""
        g0, jg0, o_val, j_diag, s = self._jac_parts
        e_rows = ca.MX(self._big_e[rows, :])
        return ca.Function("nlp_jac_g", [self._x, self._p], [g0[rows] + ca.mtimes(e_rows, o_val),
                                                             jg0[rows, :] + ca.mtimes(ca.mtimes(e_rows, j_diag), s)],
                           ["x", "p"], ["g", "jac_g_x"])
