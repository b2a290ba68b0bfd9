"""Write a discrete state-space model to .npz (numpy) or .mat (MATLAB, scipy.io.savemat), atomically.

Both files hold the same variables: ``A``, ``B``, ``C``, ``D`` (float64 matrices), ``dt`` (s),
``states``, ``inputs``, ``outputs`` (names), and any extra scalars or strings the caller adds (the trim
point, the motor time constant, the gains).  In MATLAB: ``load('cl.mat'); sys = ss(A, B, C, D, dt)``;
in Python: ``z = np.load('cl.npz'); control.ss(z['A'], z['B'], z['C'], z['D'], float(z['dt']))``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import control

#: File extensions ``save_state_space`` writes, and the format of each.
FORMATS: dict[str, str] = {".npz": "numpy", ".mat": "MATLAB"}


class SaveError(ValueError):
    """The output path cannot be written (wrong extension, missing or unwritable folder, a folder)."""


def check_output_path(path: str | Path) -> Path:
    """The path if a state-space file can be written there, else SaveError (checked before any work:
    the extension, that it is not a folder, and that its folder exists and is writable)."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise SaveError(f"{path}: the file must end in {' or '.join(FORMATS)} (numpy or MATLAB)")
    if path.is_dir():
        raise SaveError(f"{path}: is a folder, not a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise SaveError(f"{path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SaveError(f"{path}: the folder {parent} is not writable")
    return path


def state_space_arrays(sys: control.StateSpace) -> dict[str, Any]:
    """The variables of the file: matrices, sample time and names."""
    return {
        "A": np.asarray(sys.A, dtype=float), "B": np.asarray(sys.B, dtype=float),
        "C": np.asarray(sys.C, dtype=float), "D": np.asarray(sys.D, dtype=float),
        "dt": float(sys.dt) if sys.dt not in (None, True) else 0.0,
        "states": np.array(list(sys.state_labels), dtype=object),
        "inputs": np.array(list(sys.input_labels), dtype=object),
        "outputs": np.array(list(sys.output_labels), dtype=object),
    }


def save_state_space(path: str | Path, sys: control.StateSpace, extra: dict[str, Any] | None = None) -> Path:
    """Write ``sys`` (and ``extra`` variables) to ``path`` (.npz or .mat by extension), atomically:
    a temporary file in the same folder, then ``os.replace``.  Raises SaveError for a bad path and
    OSError (e.g. a full disk) with nothing left behind."""
    from scipy.io import savemat

    path = check_output_path(path)
    data = state_space_arrays(sys)
    for k, v in (extra or {}).items():
        data[k] = v
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent if str(path.parent) else ".")
    try:
        with os.fdopen(fd, "wb") as f:
            if path.suffix.lower() == ".npz":
                np.savez(f, **{k: (np.array([str(s) for s in v]) if isinstance(v, np.ndarray) and v.dtype == object
                                   else v) for k, v in data.items()})
            else:
                savemat(f, {k: (np.array([str(s) for s in v], dtype=object) if isinstance(v, np.ndarray)
                                and v.dtype == object else v) for k, v in data.items()},
                        do_compression=True, oned_as="column")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
