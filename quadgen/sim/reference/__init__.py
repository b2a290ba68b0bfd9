"""Reference trajectories: the paper's circuit, the smooth families, the analytic circuit state and the
square of position steps (position (NED) and yaw as functions of time).

Deliberately empty of imports: import the submodules you need.
"""
