"""Render the trained actor as single-precision C for the flight controller (and check it on the host).

`render_actor_c(arrays, source)` turns the arrays of `Actor.export_arrays()` (docs/CONTRACTS.md) into
`quadgen_actor.h` / `quadgen_actor.c` through the jinja2 templates in `templates/c/`.  Every weight is
a `static const float` printed with `%.9g` of its float32 value and an `f` suffix, which reads back
bit-exactly.  The C mirrors `Actor`: normalise, three tanh layers, clip to [-1, 1]; non-finite inputs
or outputs give zeros (manual gains) and a status bit.

Host helpers used by the tests and by the firmware check: `actor_forward_numpy` (float64 reference),
`random_actor_arrays` (a fixed-seed stand-in until a trained actor exists) and `HostActor` (the
rendered C compiled with the host gcc and called through ctypes).
"""

from __future__ import annotations

import ctypes
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

#: Repository root (templates/ lives next to the quadgen package).
REPO_ROOT = Path(__file__).resolve().parents[2]
HEADER_TEMPLATE = "quadgen_actor.h.j2"
SOURCE_TEMPLATE = "quadgen_actor.c.j2"

#: Array names and shapes (n_obs, n_h1, n_h2, n_act = 12, 128, 128, 5), CONTRACTS.md "Actor".
N_OBS, N_H1, N_H2, N_ACT = 12, 128, 128, 5
ARRAY_SHAPES: dict[str, tuple[int, ...]] = {
    "obs_mean": (N_OBS,),
    "obs_scale": (N_OBS,),
    "W1": (N_H1, N_OBS),
    "b1": (N_H1,),
    "W2": (N_H2, N_H1),
    "b2": (N_H2,),
    "W3": (N_ACT, N_H2),
    "b3": (N_ACT,),
}
#: The training envelope of the observation (quadgen/deploy/envelope.py), optional: centre and inverse
#: half-width of each element (u = (S - c) / h; the run-time guard of quadgen/model/guard.py trips at
#: |u| > 1).  Without it the envelope is unbounded for the guard (half-width 1e6).
ENVELOPE_SHAPES: dict[str, tuple[int, ...]] = {"env_center": (N_OBS,), "env_inv_halfwidth": (N_OBS,)}
NO_ENVELOPE_INV_HALFWIDTH = 1e-6
#: Status bits of quadgen_actor_infer (quadgen_actor.h).
STATUS_BAD_INPUT = 1
STATUS_BAD_OUTPUT = 2
#: The strict host flags the rendered C must pass without a warning.
HOST_CFLAGS: tuple[str, ...] = (
    "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion",
    "-Wconversion", "-Wmissing-braces",
)
#: Inner-product unroll of the portable-C layer-2 loop (must divide the hidden width; the M4F
#: assembly loop takes 16 columns per iteration).
LAYER2_UNROLL = 32
#: Output rows computed per pass (accumulators held in registers): layer 1, layer 2 in the M4F
#: assembly path (4: GCC allows 30 asm operands) and in the portable C path.
LAYER1_ROWS = 8
LAYER2_ROWS_ASM = 4
LAYER2_ROWS_C = 8
_VALUES_PER_LINE = 6


def c_float(value: float | np.floating) -> str:
    """One float32 as a C literal that reads back to exactly the same float32 (`%.9g` + `f`)."""
    v = np.float32(value)
    if not np.isfinite(v):
        raise ValueError(f"non-finite actor parameter {v!r}")
    text = f"{float(v):.9g}"
    if not any(c in text for c in ".en"):
        text += ".0"
    return text + "f"


def _c_initializer(array: np.ndarray, indent: str = "") -> str:
    """A nested-brace C initializer for a 1-D or 2-D float32 array (one brace level per dimension)."""
    if array.ndim == 1:
        values = [c_float(v) for v in array]
        if len(values) <= _VALUES_PER_LINE:
            return "{" + ", ".join(values) + "}"
        lines = [
            indent + "    " + ", ".join(values[i : i + _VALUES_PER_LINE])
            for i in range(0, len(values), _VALUES_PER_LINE)
        ]
        return "{\n" + ",\n".join(lines) + "\n" + indent + "}"
    if array.ndim == 2:
        rows = [indent + "    " + _c_initializer(row, indent + "    ") for row in array]
        return "{\n" + ",\n".join(rows) + "\n" + indent + "}"
    raise ValueError(f"only 1-D and 2-D arrays are printed, got shape {array.shape}")


def check_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Validate names and shapes (CONTRACTS.md) and return the arrays as float32."""
    missing = set(ARRAY_SHAPES) - set(arrays)
    if missing:
        raise KeyError(f"actor arrays missing: {sorted(missing)}")
    out: dict[str, np.ndarray] = {}
    for name, shape in ARRAY_SHAPES.items():
        a = np.asarray(arrays[name], dtype=np.float32)
        if a.shape != shape:
            raise ValueError(f"actor array {name} has shape {a.shape}, expected {shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"actor array {name} contains NaN or Inf")
        out[name] = a
    for name, shape in ENVELOPE_SHAPES.items():
        if name not in arrays:
            fill = 0.0 if name == "env_center" else NO_ENVELOPE_INV_HALFWIDTH
            out[name] = np.full(shape, fill, dtype=np.float32)
            continue
        a = np.asarray(arrays[name], dtype=np.float32)
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise ValueError(f"actor array {name} must be {shape[0]} finite values, got shape {a.shape}")
        if name == "env_inv_halfwidth" and not np.all(a > 0):
            raise ValueError("actor array env_inv_halfwidth must be positive")
        out[name] = a
    return out


def num_params(arrays: Mapping[str, np.ndarray]) -> int:
    """Weights and biases of the three layers (18,821 for 12-128-128-5)."""
    return int(sum(np.asarray(arrays[k]).size for k in ("W1", "b1", "W2", "b2", "W3", "b3")))


def _environment() -> jinja2.Environment:
    from quadgen.codegen.render import environment

    return environment("c")


def render_actor_c(arrays: Mapping[str, np.ndarray], source: str) -> dict[str, str]:
    """Render `{"quadgen_actor.h": ..., "quadgen_actor.c": ...}` for the given actor arrays.

    `source` names where the weights came from (a checkpoint path relative to the repository, or a
    description); it is written into the do-not-edit line of each file.  Deterministic byte for byte.
    """
    a = check_arrays(arrays)
    assert N_H1 % 16 == 0 and N_H1 % LAYER2_UNROLL == 0 and N_H1 % LAYER1_ROWS == 0
    assert N_H2 % LAYER2_ROWS_ASM == 0 and N_H2 % LAYER2_ROWS_C == 0
    if "\n" in source or "*/" in source:
        raise ValueError("source must be a single line without '*/'")
    context = {
        "source": source,
        "n_obs": N_OBS,
        "n_h1": N_H1,
        "n_h2": N_H2,
        "n_act": N_ACT,
        "num_params": num_params(a),
        "unroll": LAYER2_UNROLL,
        "rows1": LAYER1_ROWS,
        "rows2_asm": LAYER2_ROWS_ASM,
        "rows2_c": LAYER2_ROWS_C,
        "obs_mean": _c_initializer(a["obs_mean"]),
        "obs_scale": _c_initializer(a["obs_scale"]),
        "env_center": _c_initializer(a["env_center"]),
        "env_inv_halfwidth": _c_initializer(a["env_inv_halfwidth"]),
        "W1": _c_initializer(a["W1"]),
        "b1": _c_initializer(a["b1"]),
        "W2": _c_initializer(a["W2"]),
        "b2": _c_initializer(a["b2"]),
        "W3T": _c_initializer(np.ascontiguousarray(a["W3"].T)),
        "b3": _c_initializer(a["b3"]),
    }
    env = _environment()
    return {
        "quadgen_actor.h": env.get_template(HEADER_TEMPLATE).render(context),
        "quadgen_actor.c": env.get_template(SOURCE_TEMPLATE).render(context),
    }


def write_actor_c(arrays: Mapping[str, np.ndarray], out_dir: Path, source: str) -> dict[str, Path]:
    """Render and write the actor files into `out_dir`; returns {file name: path}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for name, text in render_actor_c(arrays, source).items():
        path = out_dir / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        paths[name] = path
    return paths


def random_actor_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    """Fixed-seed actor arrays with the contract's shapes and a realistic scale (~1/sqrt(fan_in))."""
    rng = np.random.default_rng(seed)

    def layer(n_out: int, n_in: int) -> tuple[np.ndarray, np.ndarray]:
        bound = 1.0 / np.sqrt(n_in)
        w = rng.uniform(-bound, bound, size=(n_out, n_in))
        b = rng.uniform(-bound, bound, size=n_out)
        return w.astype(np.float32), b.astype(np.float32)

    w1, b1 = layer(N_H1, N_OBS)
    w2, b2 = layer(N_H2, N_H1)
    w3, b3 = layer(N_ACT, N_H2)
    return {
        "obs_mean": rng.normal(0.0, 0.5, N_OBS).astype(np.float32),
        "obs_scale": rng.uniform(0.5, 2.0, N_OBS).astype(np.float32),
        "W1": w1, "b1": b1, "W2": w2, "b2": b2, "W3": w3, "b3": b3,
    }


def random_observations(n: int, seed: int = 1, spread: float = 2.0) -> np.ndarray:
    """`n` float32 observation vectors, normal around 0 with standard deviation `spread`."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, N_OBS)) * spread).astype(np.float32)


def actor_forward_numpy(arrays: Mapping[str, np.ndarray], obs: np.ndarray) -> np.ndarray:
    """Float64 reference of the deployed actor on (N, 12) observations -> (N, 5) in [-1, 1].

    The float32 parameters and observations are widened exactly to float64; all arithmetic is double.
    """
    a = {k: np.asarray(v, dtype=np.float64) for k, v in check_arrays(arrays).items()}
    z = (np.asarray(obs, dtype=np.float64) - a["obs_mean"]) * a["obs_scale"]
    h1 = np.tanh(z @ a["W1"].T + a["b1"])
    h2 = np.tanh(h1 @ a["W2"].T + a["b2"])
    return np.clip(np.tanh(h2 @ a["W3"].T + a["b3"]), -1.0, 1.0)


def compile_host(sources: list[Path], output: Path, include_dirs: list[Path] | None = None,
                 flags: tuple[str, ...] = HOST_CFLAGS, cc: str = "gcc") -> Path:
    """Compile C sources into a host shared library with the strict flags; raises on any warning."""
    output.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, *flags, "-fPIC", "-shared", "-o", str(output)]
    cmd += [f"-I{d}" for d in (include_dirs or [])]
    cmd += [str(s) for s in sources] + ["-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"host compile failed: {' '.join(cmd)}\n{proc.stderr}")
    return output


#: Host-only batch entry points compiled next to the actor (a ctypes call per vector costs more than
#: the inference itself).
HOST_BATCH_SOURCE = """/* quadgen host-only batch shim around quadgen_actor.c (quadgen.deploy.actor_export). */
#include <stdint.h>

#include "quadgen_actor.h"

void quadgen_actor_infer_batch(const float *obs, float *n, int32_t *status, int32_t count);
void quadgen_actor_tanhf_batch(const float *x, float *y, int32_t count);

void quadgen_actor_infer_batch(const float *obs, float *n, int32_t *status, int32_t count)
{
    int32_t i;
    for (i = 0; i < count; ++i) {
        status[i] = (int32_t)quadgen_actor_infer(obs + QUADGEN_ACTOR_NUM_OBS * i,
                                                 n + QUADGEN_ACTOR_NUM_ACTIONS * i);
    }
}

void quadgen_actor_tanhf_batch(const float *x, float *y, int32_t count)
{
    int32_t i;
    for (i = 0; i < count; ++i) {
        y[i] = quadgen_actor_tanhf(x[i]);
    }
}
"""


@dataclass
class HostActor:
    """The rendered actor C compiled for the host (strict flags) and called through ctypes."""

    lib: ctypes.CDLL

    @classmethod
    def build(cls, c_dir: Path, build_dir: Path) -> HostActor:
        """Compile `c_dir/quadgen_actor.c` (+ batch shim) into `build_dir/libquadgen_actor.so`, load it."""
        build_dir = Path(build_dir)
        build_dir.mkdir(parents=True, exist_ok=True)
        shim = build_dir / "quadgen_actor_host_batch.c"
        shim.write_text(HOST_BATCH_SOURCE)
        so = compile_host([Path(c_dir) / "quadgen_actor.c", shim], build_dir / "libquadgen_actor.so",
                          include_dirs=[Path(c_dir)])
        lib = ctypes.CDLL(str(so.resolve()))
        ptr = ctypes.c_void_p
        lib.quadgen_actor_infer_batch.argtypes = [ptr, ptr, ptr, ctypes.c_int32]
        lib.quadgen_actor_infer_batch.restype = None
        lib.quadgen_actor_tanhf_batch.argtypes = [ptr, ptr, ctypes.c_int32]
        lib.quadgen_actor_tanhf_batch.restype = None
        lib.quadgen_actor_num_params.argtypes = []
        lib.quadgen_actor_num_params.restype = ctypes.c_int
        return cls(lib)

    def infer(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """quadgen_actor_infer on each row of (N, 12) obs -> (actions (N, 5) float32, status (N,) int32)."""
        x = np.ascontiguousarray(obs, dtype=np.float32).reshape(-1, N_OBS)
        out = np.zeros((x.shape[0], N_ACT), dtype=np.float32)
        status = np.zeros(x.shape[0], dtype=np.int32)
        self.lib.quadgen_actor_infer_batch(x.ctypes.data, out.ctypes.data, status.ctypes.data, x.shape[0])
        return out, status

    def tanhf(self, x: np.ndarray) -> np.ndarray:
        """quadgen_actor_tanhf on each element of an array (computed in float32)."""
        flat = np.ascontiguousarray(x, dtype=np.float32).ravel()
        out = np.empty_like(flat)
        self.lib.quadgen_actor_tanhf_batch(flat.ctypes.data, out.ctypes.data, flat.size)
        return out.reshape(np.shape(x))

    def num_params(self) -> int:
        """quadgen_actor_num_params()."""
        return int(self.lib.quadgen_actor_num_params())


def default_actor_arrays() -> tuple[dict[str, np.ndarray], str]:
    """The shipped default agent's actor arrays, or a fixed-seed random actor before one ships.

    ``make codegen`` bakes this actor into generated/c, so the C is complete on a fresh clone."""
    from quadgen.deploy.export_cli import DEFAULT_AGENT, load_actor_arrays

    if DEFAULT_AGENT.is_file():
        return load_actor_arrays(None)
    return random_actor_arrays(), "a fixed-seed random actor (no trained agent shipped yet)"
