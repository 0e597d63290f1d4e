# Parameters of the bipgait node:
#   bipgait_node --ros-args --params-file config/bipgait_node.yaml
# (installed copy: <venv>/share/bipgait_ros/config/bipgait_node.yaml). The top key is
# the node's name; rename it if you rename the node (or use /** for any node).
bipgait:
  ros__parameters:
    min_speed: 0.1          # m/s, slowest speed served
    max_speed: 2.0          # m/s, fastest speed served
    robot_file: ""          # robot YAML; "" = the packaged config/bip.yaml
    cache_dir: ""           # solved gaits; "" = $XDG_CACHE_HOME/bipgait_ros (~/.cache/bipgait_ros)
    bag_dir: ""             # rosbag2 recordings; "" = <cache_dir>/bags
    stream_rate_hz: 200.0   # Hz, rate of the streamed references
    knots_ds: 5             # spline knots, double-support phase
    knots_ss: 9             # spline knots, single-support phase
