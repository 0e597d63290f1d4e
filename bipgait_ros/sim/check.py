"""One call from a verified gait to the closed-loop verdict: what ``bipgait simulate``,
the benchmarks and the tests run."""
from __future__ import annotations

from bipgait_ros.export.ros_convention import ros_period_from_cycle
from bipgait_ros.gait.cycle import GaitCycle
from bipgait_ros.sim.inverse import inverse_dynamics_agreement
from bipgait_ros.sim.metrics import run_metrics
from bipgait_ros.sim.model import BipedModel, build
from bipgait_ros.sim.simulate import SimRun, SimSettings, simulate

GAIT_FIGURES = ("speed", "step_length", "step_time", "t_ds", "ds_share", "J",
                "energy_per_step", "peak_normal_force_ratio")


def check_gait(cycle: GaitCycle, settings: SimSettings = SimSettings(),
               biped: BipedModel | None = None,
               gait_options: dict | None = None) -> tuple[SimRun, dict, dict]:
    """(run, its metrics, the rest of sim.json: the gait's figures, its options and the
    mj_inverse agreement) for ``cycle`` tracked with ``settings``."""
    biped = biped or build(cycle.robot, settings.model)
    extra = {
        "gait": {k: cycle.figures[k] for k in GAIT_FIGURES if k in cycle.figures},
        "gait_options": gait_options or {},
        "inverse_dynamics": inverse_dynamics_agreement(biped, ros_period_from_cycle(cycle)),
    }
    run = simulate(cycle, settings, biped)
    return run, run_metrics(run), extra
