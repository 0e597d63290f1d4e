"""Closed-loop check of the served gaits in MuJoCo, a physics engine nobody here wrote.

No ROS here (the ROS client is ``bipgait_ros.ros.sim_node``). Needs the optional extra
``sim`` (the ``mujoco`` package), which ``scripts/setup.sh`` installs.

* :mod:`.model`: the MJCF of the robot, generated from ``config/bip.yaml``
  (:class:`~bipgait_ros.model.robot.RobotParams`), in ROS conventions.
* :mod:`.reference`: a served gait (looped) or walk (once) as the node streams it, and
  as MuJoCo states, torques and contact wrenches (the one conversion from the paper's
  coordinates).
* :mod:`.inverse`: ``mj_inverse`` on the reference with its own contact forces.
* :mod:`.controller` and :mod:`.simulate`: feedforward + joint PD tracking, N periods
  of a gait or a whole walk; :mod:`.metrics` its figures; :mod:`.check` all of it for
  one gait or walk.
* :mod:`.report`: sim.json, plots and the animation.
* :mod:`.live`: the same loop driven sample by sample by a streamed reference.

See docs/SIMULATION.md.
"""
