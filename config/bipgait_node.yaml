# Parameters of the bipgait node:
#   bipgait_node --ros-args --params-file config/bipgait_node.yaml
# (installed copy: <venv>/share/bipgait_ros/config/bipgait_node.yaml). The top key is
# the node's name; rename it if you rename the node (or use /** for any node).
# Read-only (fixed at start-up): robot_file, cache_dir, bag_dir, knots_ds, knots_ss,
# max_iter, the gait-quality options, solver_workers, prewarm_speeds, seed_dir. The others
# may be changed while it runs.
bipgait:
  ros__parameters:
    min_speed: 0.1          # m/s, slowest speed served
    max_speed: 2.0          # m/s, fastest speed served
    robot_file: ""          # robot YAML; "" = the packaged config/bip.yaml
    cache_dir: ""           # solved gaits; "" = $XDG_CACHE_HOME/bipgait_ros (~/.cache/bipgait_ros)
    bag_dir: ""             # rosbag2 recordings; "" = <cache_dir>/bags
    stream_rate_hz: 200.0   # Hz, rate of the streamed references and of the recorded bags (<= 10000)
    trajectory_rate_hz: 100.0  # Hz, points of the served JointTrajectory (response, latched
                            # ~/trajectory, bags' trajectory), exact pos/vel/acc; 0 < rate <= 1000
    stream_on_success: true # start streaming a gait as soon as a request served it
    bag_periods: 1          # gait periods recorded in each bag (1 to 100)
    max_queued_solves: 16   # new speeds solved or waiting at once; more are refused (busy)
    knots_ds: 5             # spline knots, double-support phase
    knots_ss: 9             # spline knots, single-support phase
    max_iter: 3000          # IPOPT iteration limit (as `bipgait solve`)
    seed_dir: ""            # a `bipgait sweep --out` directory: its verified gaits of this
                            # robot_file (same hash) seed the cache (docs/SWEEP.md)
    # Gait-quality constraints (docs/MODEL.md; read-only). formulation "paper" gives the
    # paper's section 4 (virtual obstacle, no back-off, T_DS >= 0.02 s, no force bound)
    # whatever the next five say.
    formulation: "quality"  # "quality" or "paper"
    swing_clearance: "profile"  # "profile": heel and toe above clearance_height; "obstacle": eq. (35)
    clearance_height: 0.02  # m, swing heel and toe above the ground outside the windows
    clearance_window: 0.25  # share of single support at lift-off and touch-down (ramps)
    clearance_backoff: 0.003  # m added to the clearance in the NLP (1 kHz check at zero tolerance)
    contact_backoff: 5.0    # N spared in unilaterality, friction, normal-force bound (0.0: none)
    min_double_support: 0.05 # s, shortest double support
    max_normal_force: 2.0   # peak total normal ground force, in weights (0.0: no bound)
    solver_workers: 1       # solver processes; each builds its solver once (3-4 s) and keeps it
    # prewarm_speeds: [0.4, 0.8]   # m/s solved in the background at start-up (omit for none)
    # Walking (~/set_speed, ~/cmd_vel; docs/WALKING.md), read-only:
    walk_worker_at_start: true  # the walk worker starts with the node (false: with the first speed command)
    # walk_prewarm_speeds: [0.4]   # m/s: transitions to the 0.1 m/s neighbours solved at start-up
    walk_max_speed_change: 0.2  # m/s, largest change one transition step is asked to make
    walk_solve_timeout_s: 600.0 # s, a speed command whose steps are not solved by then is dropped
