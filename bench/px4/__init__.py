"""PX4 SITL + SIH mission harness for quadgen (see docs/px4_sih.md).

- :mod:`px4.tree`: a PX4 tree (px4-tree OUT dir): version, stock and module builds, warning count;
- :mod:`px4.vehicle`: the SIH vehicle and boot parameters from quadgen's parameters;
- :mod:`px4.process`: one PX4 SITL process (fresh working dir, pxh clients, shutdown by PID);
- :mod:`px4.reference`: the paper task's circle window with velocity and acceleration feed-forward;
- :mod:`px4.mission`: the scripted mission over MAVLink (pymavlink);
- :mod:`px4.ulog_metrics`: the run's figures from the flight ULog (pyulog);
- :mod:`px4.sitl_compare`: the same trajectory and vehicle through ``quadgen sitl``.
"""
