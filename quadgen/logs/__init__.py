"""PX4 flight logs (ULog): the paper's metrics and figures on a real flight, its replay in quadgen's
simulator, and a vehicle model fitted to it (`quadgen log`, `quadgen replay`, `quadgen identify`).

- :mod:`reader`: parsing (pyulog), clear refusals, topics on one time base;
- :mod:`integrity`: what a damaged log lost (truncation, corruption, dropouts), its refusal and ``--force``;
- :mod:`signals`: attitude, references, position, motors from the standard PX4 topics;
- :mod:`resample`: sample-and-hold and interpolation onto a uniform grid with gap limits;
- :mod:`segments`: armed and airborne intervals, ``--from``/``--to`` windows;
- :mod:`metrics`: ||e_eta||, eq (26) at the agent rate, position error, motor saturation;
- :mod:`reference`: the flown reference as a quadgen trajectory CSV;
- :mod:`replay`: that reference flown through the simulator, log vs simulation;
- :mod:`identify_data`, :mod:`identify`: least squares of the symbolic plant on the log;
- ``*_cli``: argument parsing of the three commands.
"""

from quadgen.logs.errors import LogError

__all__ = ["LogError"]
