"""The exported controller as a robot process: the Go1's low-level UDP interface (``wire``), a
MuJoCo robot that speaks it (``sim_robot``), the safety supervisor (``supervisor``), the real-time
loop (``loop``), the step log and its plot (``steplog``). docs/deploy.md, "Running on a
robot-style interface"."""
