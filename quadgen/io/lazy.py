"""Classes defined on first use: a module's PEP 562 ``__getattr__`` for what subclasses a heavy library.

A class that subclasses torch's ``nn.Module`` or gymnasium's ``Env`` cannot be written at the top of a
module without importing the library when the module is imported, which every command would then pay
for (tests/test_fast_start.py).  Such a module writes its heavy definitions in one function that imports
the library and returns them by name, and sets ::

    __getattr__ = lazy_attributes(__name__, ("Actor", "Critic"), _torch_classes)

The first access to one of the names (``networks.Actor``) runs the function once, also when threads ask
at once, binds everything it returned in the module (later accesses are plain attribute lookups) and
names each class it defined as if written at the module's top (``__module__``, ``__qualname__``: what
pickling, ``repr`` and gymnasium's entry points see).  Used by ``quadgen/rl/networks.py`` and
``quadgen/sim/learning/env.py`` (docs/architecture.md, "Imports at the top").
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["lazy_attributes"]


def lazy_attributes(module: str, names: Iterable[str], define: Callable[[], dict[str, Any]]) -> Callable[[str], Any]:
    """The ``__getattr__`` of ``module`` that defines ``names`` by ``define()`` on first access.

    ``define`` returns a dict of everything it defined (it may hold more than ``names``: a base class,
    say); all of it is bound in the module.  The classes ``define`` itself defined (its locals) are
    placed in ``module`` under their key.  The returned function carries ``lazy_names`` (the names it
    defines).
    """
    lazy = tuple(names)
    lock = threading.RLock()
    defined: dict[str, Any] = {}

    def definitions() -> dict[str, Any]:
        with lock:  # one definition, also when threads ask at once
            if not defined:
                found = define()
                local = f"{define.__qualname__}.<locals>."
                for key, value in found.items():
                    if isinstance(value, type) and value.__qualname__.startswith(local):
                        value.__module__, value.__qualname__ = module, key
                vars(sys.modules[module]).update(found)
                defined.update(found)
        return defined

    def __getattr__(name: str) -> Any:
        if name in lazy:
            return definitions()[name]
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    __getattr__.lazy_names = lazy  # type: ignore[attr-defined]
    return __getattr__
