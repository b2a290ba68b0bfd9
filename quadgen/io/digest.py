"""Digests of named arrays: one definition for the checkpoint, the weights file and the generated C.

``arrays_digest`` is the SHA-256 over every array of a mapping, in sorted name order, of
``name``, ``dtype``, ``shape`` and the little-endian bytes of the C-ordered array.  It does not depend
on how the arrays were stored (a torch state dict, a JSON weights file, a C initialiser read back), only
on their values, so the same network gives the same digest in each place it travels through.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import numpy as np

#: Digest format tag, written beside every digest so a later definition can be told apart.
DIGEST_KIND = "sha256-arrays-v1"


def as_array(value: Any) -> np.ndarray:
    """A numpy view of a numpy array, a torch tensor (detached, on the CPU) or a nested list."""
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value)


def arrays_digest(arrays: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the named arrays' names, dtypes, shapes and values (see the module docstring)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(as_array(arrays[name]))
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes(order="C"))
    return h.hexdigest()
