"""The 1 kHz verification (verify.py) reads the instants' outputs through the compiled value
blocks of derivatives.py (GaitNLP.use_compiled_instants); they must be the instant
functions' own values."""
import numpy as np

from bipgait_ros.gait.verify import sample_step


def test_the_compiled_instants_give_the_virtual_machines_samples(solver, table):
    nlp = solver.nlp
    assert solver.derivatives.compiled and set(nlp._compiled_instants) == {"double_support", "single_support"}
    k = int(np.argmin(np.abs(table.speeds - 0.8)))
    z, speed = table.z[k], float(table.speeds[k])
    compiled = sample_step(nlp, z, speed)
    blocks = nlp._compiled_instants
    try:
        nlp.use_compiled_instants({})  # CasADi's virtual machine on the SX instant functions
        interpreted = sample_step(nlp, z, speed)
    finally:
        nlp.use_compiled_instants(blocks)
    for name, values in interpreted[0].items():
        scale = max(1.0, float(np.max(np.abs(values))))
        np.testing.assert_allclose(compiled[0][name], values, rtol=0, atol=1e-9 * scale, err_msg=name)
    assert compiled[2]["passed"] and interpreted[2]["passed"]
    assert compiled[2]["worst_family"] == interpreted[2]["worst_family"]
    assert abs(compiled[2]["worst_fraction"] - interpreted[2]["worst_fraction"]) < 1e-6
    assert compiled[1]["J"] == interpreted[1]["J"]
