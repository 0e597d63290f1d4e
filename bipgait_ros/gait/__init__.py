"""The paper's parametric optimisation of a whole gait step (sections 4-5)."""
