# One step of a walk from the current one on (bipgait_ros/gait/walk_engine.py).
int32 index             # step index in the walk (0 = its first step)
string kind             # "start", "cycle", "transition" or "stop"
float64 from_speed      # m/s: the gait the step leaves (0 = rest)
float64 to_speed        # m/s: the gait the step leads into (0 = rest)
float64 start_time      # s into the walk (stream time) at which the step starts; NaN while being solved
float64 duration        # s; NaN while being solved
float64 step_length     # m; NaN while being solved
bool committed          # in the walk: it will be streamed as it is
