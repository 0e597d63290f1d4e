# What the walking robot does now (~/walk_state): published at each step and phase
# switch of the stream and whenever the plan changes.
builtin_interfaces/Time stamp   # stamp of the stream sample it describes (or of the change)
string state                    # "idle", "start_step", "walking", "stop_step"
float64 current_speed           # m/s: mean speed of the step streamed now (0 at rest)
float64 target_speed            # m/s: the speed commanded (0 = stop)
int32 step_index                # index of the step streamed now in the walk (-1: none)
string step_kind                # its kind ("" when none)
string phase                    # "DS" (double support), "SS" (single support) or "" when none
float64 time_into_step          # s since the step started
float64 walk_time               # s into the walk (the stream's walk time)
string event                    # the latest change of plan, in words (why a command was refused, ...)
PlannedStep[] planned_steps     # from the current step on: committed, then being solved
