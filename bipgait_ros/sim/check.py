"""One call from a verified gait or walk to the closed-loop verdict: what ``bipgait
simulate``, the benchmarks and the tests run."""
from __future__ import annotations

from bipgait_ros.gait.cycle import GaitCycle
from bipgait_ros.sim.inverse import inverse_dynamics_agreement
from bipgait_ros.sim.metrics import run_metrics
from bipgait_ros.sim.model import BipedModel, build
from bipgait_ros.sim.reference import Reference, cycle_reference, walk_reference
from bipgait_ros.sim.simulate import SimRun, SimSettings, simulate

GAIT_FIGURES = ("speed", "step_length", "step_time", "t_ds", "ds_share", "J",
                "energy_per_step", "peak_normal_force_ratio")


def check_reference(reference: Reference, settings: SimSettings, biped: BipedModel | None = None,
                    gait_options: dict | None = None) -> tuple[SimRun, dict, dict]:
    """(run, its metrics, the rest of sim.json: the gait's figures (a walk's: per step),
    its options and the mj_inverse agreement) for ``reference`` tracked with ``settings``."""
    biped = biped or build(reference.robot, settings.model)
    figures = [{k: s.figures[k] for k in GAIT_FIGURES if k in s.figures} for s in reference.steps]
    extra = {
        "gait": figures[0] if reference.loop else [
            {"kind": kind, **f} for kind, f in zip(reference.kinds, figures)],
        "gait_options": gait_options or {},
        "inverse_dynamics": inverse_dynamics_agreement(biped, reference.period),
    }
    run = simulate(reference, settings, biped)
    return run, run_metrics(run), extra


def check_gait(cycle: GaitCycle, settings: SimSettings = SimSettings(),
               biped: BipedModel | None = None,
               gait_options: dict | None = None) -> tuple[SimRun, dict, dict]:
    """:func:`check_reference` of a gait, its period looped ``settings.periods`` times."""
    return check_reference(cycle_reference(cycle), settings, biped, gait_options)


def check_walk(walk, settings: SimSettings = SimSettings(periods=1), biped: BipedModel | None = None,
               gait_options: dict | None = None) -> tuple[SimRun, dict, dict]:
    """:func:`check_reference` of a walk (``gait.walk.Walk``), from its first step's initial
    state to its last step's end."""
    return check_reference(walk_reference(walk), settings, biped, gait_options)
