# Parameters of the bipgait node:
#   bipgait_node --ros-args --params-file config/bipgait_node.yaml
# (installed copy: <venv>/share/bipgait_ros/config/bipgait_node.yaml). The top key is
# the node's name; rename it if you rename the node (or use /** for any node).
# Read-only (fixed at start-up): robot_file, cache_dir, bag_dir, knots_ds, knots_ss,
# max_iter, solver_workers, prewarm_speeds. The others may be changed while it runs.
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
    solver_workers: 1       # solver processes; each builds its solver once (3-4 s) and keeps it
    # prewarm_speeds: [0.4, 0.8]   # m/s solved in the background at start-up (omit for none)
