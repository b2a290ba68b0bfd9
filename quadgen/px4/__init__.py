"""PX4 SITL + SIH: quadgen's PX4 module and stock PX4 side by side (``quadgen px4``; docs/px4_sih.md).

- :mod:`quadgen.px4.tree`: a PX4 tree (px4-tree OUT dir): version, stock and module builds, warning count;
- :mod:`quadgen.px4.vehicle`: the SIH vehicle and boot parameters from quadgen's parameters;
- :mod:`quadgen.px4.process`: one PX4 SITL process (fresh working dir, pxh clients, shutdown by PID);
- :mod:`quadgen.px4.reference`: the Offboard windows: the paper's circle with velocity and
  acceleration feed-forward, the square of position steps;
- :mod:`quadgen.px4.mission`: the scripted mission over MAVLink (pymavlink);
- :mod:`quadgen.px4.run`: one run (boot, mission, ULog analysis, checks);
- :mod:`quadgen.px4.ulog_metrics`: the run's figures from the flight ULog (pyulog);
- :mod:`quadgen.px4.sitl_compare`: the same trajectory and vehicle through ``quadgen sitl``;
- :mod:`quadgen.px4.benchmark`: the benchmark (build, the runs, the record); ``px4_cli``: the command.
"""
