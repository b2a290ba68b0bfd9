"""The PX4 comparison matrix: which missions, vehicles and controllers ``quadgen px4 --matrix``
flies, read from a TOML file (the shipped one is ``quadgen/data/px4_matrix.toml``; docs/px4_sih.md,
"The matrix").

Every mission on the nominal vehicle with the nominal controllers, and the variant missions on
every variant with the variant controllers.  A variant changes the flown vehicle only (SIH's
parameters; the controllers are told the nominal one): ``lag_s`` replaces the motor time constant,
``scale`` multiplies SIH parameters of the nominal vehicle, ``set`` gives SIH parameters outright;
``changes`` are SIH parameters set during the flight (quadgen.px4.changes), each a table with ``at_s``
(after the take-off reached its height), optional ``ramp_s``, and ``set`` and/or ``scale`` (of the
nominal vehicle's value).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadgen.data.artefacts import PX4_MATRIX, shipped_path
from quadgen.px4.changes import ChangeError, ParamChange
from quadgen.px4.missions import MISSIONS
from quadgen.px4.vehicle import SIH_T_TAU_MIN

#: The matrix the package ships.
DEFAULT_MATRIX = shipped_path(PX4_MATRIX)
_TOP_KEYS = {"runs", "speed", "lag_s", "nominal", "variants", "variant"}
_GROUP_KEYS = {"missions", "controllers"}
_VARIANT_KEYS = {"name", "lag_s", "scale", "set", "changes"}
_CHANGE_KEYS = {"at_s", "ramp_s", "scale", "set"}


class MatrixError(ValueError):
    """A matrix file that cannot be flown (one line for the user)."""


@dataclass(frozen=True)
class Variant:
    """One flown vehicle: a name, its motor lag, and SIH overrides (scale factors and values)."""

    name: str
    lag_s: float
    scale: tuple[tuple[str, float], ...] = ()
    set: tuple[tuple[str, float], ...] = ()
    changes: tuple[ParamChange, ...] = ()

    def overrides(self, nominal: dict[str, float]) -> dict[str, float]:
        """SIH parameters that differ from the nominal vehicle ``nominal`` (sih_vehicle's)."""
        out = {k: nominal[k] * f for k, f in self.scale}
        out.update(dict(self.set))
        return {k: round(v, 9) for k, v in out.items()}


@dataclass(frozen=True)
class CellSpec:
    """One cell of the matrix: a mission, a vehicle, a controller (a ``--controller`` name)."""

    mission: str
    variant: Variant
    controller: str

    @property
    def key(self) -> str:
        """A file-name-safe key of the cell (the raw runs are stored under it)."""
        v = "".join(ch if ch.isalnum() or ch in ".-" else "_" for ch in self.variant.name)
        return f"{self.mission}__{v}__{self.controller}"


@dataclass(frozen=True)
class Matrix:
    runs: int
    speed: float
    cells: tuple[CellSpec, ...]
    source: str


def _number(where: str, value: Any, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or (positive and not value > 0):
        raise MatrixError(f"{where}: {value!r} is not a {'positive ' if positive else ''}finite number")
    return float(value)


def _names(where: str, value: Any, known: tuple[str, ...]) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise MatrixError(f"{where}: give a non-empty list of names")
    bad = [v for v in value if v not in known]
    if bad:
        raise MatrixError(f"{where}: unknown {bad[0]!r}, one of {', '.join(known)}")
    return tuple(dict.fromkeys(value))


def _sih_table(where: str, value: Any, known: dict[str, float], factor: bool,
               allow_lag: bool = False) -> tuple[tuple[str, float], ...]:
    if not isinstance(value, dict):
        raise MatrixError(f"{where}: give a table of SIH parameters")
    out = []
    for k, v in value.items():
        if k not in known or (k == "SIH_T_TAU" and not allow_lag):
            raise MatrixError(f"{where}: {k!r} is not an SIH vehicle parameter (the motor lag is lag_s)")
        signed = k in ("SIH_IXY", "SIH_IXZ", "SIH_IYZ") and not factor
        drag = k in ("SIH_KDV", "SIH_KDW") and not factor
        x = _number(f"{where}.{k}", v, positive=not (signed or drag))
        if drag and x < 0:
            raise MatrixError(f"{where}.{k}: {v!r} must not be negative")
        out.append((k, x))
    return tuple(out)


def _changes(where: str, value: Any, nominal: dict[str, float]) -> tuple[ParamChange, ...]:
    """The in-flight changes of a variant; ``scale`` multiplies the nominal vehicle's value."""
    if not isinstance(value, list) or not all(isinstance(c, dict) and set(c) <= _CHANGE_KEYS and "at_s" in c
                                              for c in value):
        raise MatrixError(f"{where}: give a list of tables with at_s and set and/or scale (and ramp_s)")
    out = []
    for i, c in enumerate(value):
        w = f"{where}[{i}]"
        scaled = {k: nominal[k] * f for k, f in _sih_table(f"{w}.scale", c.get("scale", {}), nominal, True,
                                                           allow_lag=True)}
        scaled.update(_sih_table(f"{w}.set", c.get("set", {}), nominal, False, allow_lag=True))
        try:
            out.append(ParamChange(_number(f"{w}.at_s", c["at_s"], positive=False),
                                   tuple((k, round(v, 9)) for k, v in scaled.items()),
                                   _number(f"{w}.ramp_s", c.get("ramp_s", 0.0), positive=False)))
        except ChangeError as exc:
            raise MatrixError(f"{w}: {exc}") from None
    return tuple(out)


def load_matrix(path: Path, nominal_sih: dict[str, float], controllers: tuple[str, ...]) -> Matrix:
    """The matrix in ``path``, checked against SIH's parameters (``nominal_sih``) and the
    controller names ``controllers``; MatrixError with one line for anything wrong."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise MatrixError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MatrixError(f"{path}: not valid TOML ({exc})") from None
    extra = set(raw) - _TOP_KEYS
    if extra:
        raise MatrixError(f"{path}: unknown key {sorted(extra)[0]!r} (known: {', '.join(sorted(_TOP_KEYS))})")
    runs = raw.get("runs", 3)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise MatrixError(f"{path}: runs = {runs!r}: a whole number of at least 1")
    speed = _number(f"{path}: speed", raw.get("speed", 1.0))
    lag = _number(f"{path}: lag_s", raw.get("lag_s", 0.05))
    if lag < SIH_T_TAU_MIN:
        raise MatrixError(f"{path}: lag_s = {lag:g}: SIH's motor model needs >= {SIH_T_TAU_MIN} s")
    groups = {}
    for g in ("nominal", "variants"):
        tbl = raw.get(g)
        if g == "variants" and tbl is None and not raw.get("variant"):
            groups[g] = ((), ())           # a matrix of the nominal vehicle only
            continue
        if not isinstance(tbl, dict) or set(tbl) - _GROUP_KEYS or not set(tbl) >= _GROUP_KEYS:
            raise MatrixError(f"{path}: [{g}] needs exactly missions = [...] and controllers = [...]")
        groups[g] = (_names(f"{path}: {g}.missions", tbl["missions"], tuple(MISSIONS)),
                     _names(f"{path}: {g}.controllers", tbl["controllers"], controllers))
    nominal = Variant("nominal", lag)
    variants = []
    for i, v in enumerate(raw.get("variant", [])):
        where = f"{path}: variant {i + 1}"
        if not isinstance(v, dict) or set(v) - _VARIANT_KEYS or not isinstance(v.get("name"), str) or not v["name"]:
            raise MatrixError(f"{where}: give name = \"...\" and any of lag_s, scale, set")
        vl = _number(f"{where}.lag_s", v.get("lag_s", lag))
        if vl < SIH_T_TAU_MIN:
            raise MatrixError(f"{where}.lag_s = {vl:g}: SIH's motor model needs >= {SIH_T_TAU_MIN} s")
        var = Variant(v["name"], vl, _sih_table(f"{where}.scale", v.get("scale", {}), nominal_sih, True),
                      _sih_table(f"{where}.set", v.get("set", {}), nominal_sih, False),
                      _changes(f"{where}.changes", v.get("changes", []), nominal_sih | {"SIH_T_TAU": vl}))
        if var.lag_s == lag and not var.scale and not var.set and not var.changes:
            raise MatrixError(f"{where} ({var.name}): the nominal vehicle again")
        variants.append(var)
    names = [v.name for v in variants]
    if len(set(names)) != len(names) or "nominal" in names:
        raise MatrixError(f"{path}: variant names must be distinct and not 'nominal'")
    cells = [CellSpec(m, nominal, c) for m in groups["nominal"][0] for c in groups["nominal"][1]]
    cells += [CellSpec(m, v, c) for v in variants for m in groups["variants"][0] for c in groups["variants"][1]]
    return Matrix(runs, speed, tuple(cells), str(path))
