# The BIP sagittal biped (Saidouni & Bessonnet 2003, Table I) as ../shared/design/MODEL.md
# fixes it. This file is the single source of the robot's data: edit it alone to model
# another planar biped with the same topology. SI units, angles in radians.
name: BIP
gravity: 9.81

# Link data, Table I. com = (a, b) in the link frame: origin at the proximal joint,
# x along the link axis (proximal -> distal), y rotated +90 deg from x.
# inertia_joint: moment of inertia about the proximal joint axis.
links:
  trunk: {length: 0.60, mass: 66.11, com: [0.391, 0.029], inertia_joint: 18.99}
  thigh: {length: 0.41, mass: 10.9, com: [0.160, -0.005], inertia_joint: 1.02}
  shin:  {length: 0.41, mass: 6.11, com: [0.152, 0.005], inertia_joint: 0.72}
  # The foot's frame: origin at the ankle, x along the sole (heel -> toe); its com is
  # 0.045 m forward of the ankle and 0.042 m below it (toward the sole).
  foot:  {length: 0.29, mass: 2.34, com: [0.045, -0.042], inertia_joint: 0.07}

# Foot geometry (not in the paper; MODEL.md's choice).
foot_geometry:
  ankle_height: 0.08     # ankle above the sole line
  heel_back: 0.07        # heel A behind the ankle's projection on the sole
  toe_forward: 0.22      # toe B ahead of it (heel_back + toe_forward = sole length)

# Actuator and joint limits (MODEL.md defaults). Relative joint angles are zero at
# upright stance: hip = q_thigh - q3 + pi, knee = q_shin - q_thigh,
# ankle = q_foot - q_shin - pi/2.
limits:
  torque: {hip: 400.0, knee: 400.0, ankle: 250.0}     # |u| <= value, N m
  hip: [-0.6, 1.6]
  knee: [-2.2, -0.01]    # knee counter-flexion avoidance (eq. 33): q_shin - q_thigh < 0
  ankle: [-0.8, 0.8]

# Gait environment and criterion (paper section 6).
ground:
  friction: 0.6666666666666666   # f = 2/3 (eqs. 31-32)
  obstacle_height: 0.02          # apex c of the virtual obstacle (eq. 35), m
criterion:
  xi: 0.5                        # J = (1 - xi) J_DS + xi J_SS (eq. 58)
  torque_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # diagonal of W on (u4..u9)
