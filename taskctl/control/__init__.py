"""The control core: tasks, limits, the stack solvers and the controller. No Zenoh, no Rerun."""
