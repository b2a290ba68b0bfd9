"""Build hook of the wheel: the trees beside the package go into it (docs/architecture.md, "Packaging").

The metadata is in pyproject.toml.  A source checkout keeps ``generated/``, ``templates/``, ``configs/``,
``firmware/`` and ``px4_app/`` (the PX4 module's source) at the top level, where ``make codegen`` writes
and ``codegen --check`` guards them; ``build_py`` copies each into the built package as ``quadgen/_<name>``
(quadgen/codegen/paths.py reads them there when quadgen runs installed).  Byte copies: the wheel flies
the committed generated code.
"""

import os
import shutil

from setuptools import setup
from setuptools.command.build_py import build_py

#: The trees copied into the package (quadgen.codegen.paths.TREES).
TREES = ("generated", "templates", "configs", "firmware", "px4_app")
#: What is never copied (caches and compiled files next to the sources).
SKIP = shutil.ignore_patterns("__pycache__", "*.pyc", "*.o", "*.so", ".*")


class BuildPyWithTrees(build_py):
    """``build_py`` that also copies :data:`TREES` into ``quadgen/_<name>`` of the build."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):  # `pip install -e .`: the checkout's own trees are read
            return
        for name in TREES:
            target = os.path.join(self.build_lib, "quadgen", f"_{name}")
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(name, target, ignore=SKIP)


setup(cmdclass={"build_py": BuildPyWithTrees})
