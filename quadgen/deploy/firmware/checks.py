"""The firmware checks: each verified function (the actor, the generated controller step, the
autopilot with and without its agent step) is a :class:`FirmwareCheck` (what to build, what to feed
it, what it must give); :func:`run_check` builds it for the target, runs its golden vectors under
QEMU, compares with the host build of the same code and measures it.

Report keys: ``actor`` (``instr_actor``), ``controller_step`` (``instr_controller_step``),
``autopilot_step`` (the 400 Hz autopilot call without the actor, ``instr_autopilot_step``) and
``autopilot_agent_step`` (observation, actor, gain law and controller step,
``instr_autopilot_agent_step``), both with the autopilot rendered for the observation kind that
generated/c flies (the shipped agent's); the same two for every other kind, named with the kind
(``autopilot_agent_step_paper``, ...), so each observation's code is checked on the target.  Instruction
counts include the harness adapter's unpacking and packing of the vectors (a few dozen instructions).

Each check's harness adapter is rendered from its description in :mod:`quadgen.deploy.firmware.adapters`
into the check's build folder, and the golden vectors and host references pack and unpack their rows
through the same description, so the C and Python sides of a vector cannot disagree.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadgen.codegen.actor_bound import float_bound
from quadgen.codegen.actor_quant import compress, compressed_forward_numpy
from quadgen.codegen.paths import generated_dir
from quadgen.codegen.render import default_actor
from quadgen.deploy import actor_export as ax
from quadgen.deploy import autopilot_export as apx
from quadgen.deploy.firmware.adapter_c import write_adapter
from quadgen.deploy.firmware.adapters import ACTOR, AUTOPILOT, CONTROLLER, E_ETA, Adapter
from quadgen.deploy.firmware.emulator import instructions_per_call, run_vectors
from quadgen.deploy.firmware.host_harness import HostHarness
from quadgen.deploy.firmware.toolchain import cross_compile, double_symbols, max_stack_frame, size_of
from quadgen.deploy.firmware.vectors import autopilot_inputs, controller_inputs
from quadgen.model import layout
from quadgen.model.observation import KINDS
from quadgen.sim.engine.backend import load_backend

__all__ = ["CheckResult", "FirmwareCheck", "actor_check", "autopilot_checks", "controller_check", "default_checks",
           "run_check"]

CONTROLLER_FILES = ("quadgen_controller.h", "quadgen_controller.c")


@dataclass
class FirmwareCheck:
    """One function verified on the target: what to build, what to feed it, what it must give.

    `adapter` describes the harness adapter (quadgen.deploy.firmware.adapters): `run_check` renders it
    into the source folder first, so that `prepare(src_dir)` finds it there
    (``src_dir / adapter.file_name``) for the host reference.  `prepare` writes/locates the flight code
    under test and returns (C sources, include dirs): their objects give the reported flash, RAM,
    stack and double-symbol scan.  `make_inputs(rng)` gives golden input vectors and
    `reference(inputs)` the host results (outputs (N, n_out), status (N,)) to match within
    `tolerance`.  `count_inputs` is how many of the inputs the instruction count cycles over.
    `reference64(inputs)` is the exact value the code approximates (reported as ``max_dev_float64``
    over the vectors with status 0) and `bound64(inputs)` a bound (N, n_out) of the target's distance
    to it: the check fails where the distance exceeds the bound (``max_dev_over_bound64`` > 1).
    """

    name: str
    adapter: Adapter
    prepare: Callable[[Path], tuple[list[Path], list[Path]]]
    make_inputs: Callable[[np.random.Generator], np.ndarray]
    reference: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    tolerance: float = 1e-5
    count_inputs: int = 4
    count_reps: int = 4
    reference64: Callable[[np.ndarray], np.ndarray] | None = None
    bound64: Callable[[np.ndarray], np.ndarray] | None = None

    @property
    def n_in(self) -> int:
        """Floats per input vector (the adapter's)."""
        return self.adapter.n_in

    @property
    def n_out(self) -> int:
        """Floats per output vector (the adapter's)."""
        return self.adapter.n_out


@dataclass
class CheckResult:
    """What one FirmwareCheck measured."""

    name: str
    passed: bool
    max_dev: float
    max_dev_float64: float | None
    status_match: bool
    n_vectors: int
    flash_bytes: int
    ram_bytes: int
    max_stack_bytes: int
    max_stack_function: str
    double_symbols: list[str]
    instructions_per_call: float | None
    image: dict[str, int]
    notes: list[str] = field(default_factory=list)
    #: flash and RAM of each flight-code object (by file name), so that checks sharing code (the
    #: autopilot links the actor and the controller) are counted once in the report.
    object_sizes: dict[str, dict[str, int]] = field(default_factory=dict)
    #: largest |target - reference64| / bound64 (None without a bound): at most 1 to pass.
    max_dev_over_bound64: float | None = None

    def to_json(self) -> dict[str, object]:
        """A JSON-ready dict."""
        return dict(self.__dict__)


def run_check(check: FirmwareCheck, build_dir: Path, seed: int = 0,
              count_instructions: bool = True) -> CheckResult:
    """Build, run and measure one check; never raises for a mismatch (that is `passed=False`)."""
    out = Path(build_dir) / check.name
    harness = write_adapter(check.adapter, out / "src")
    sources, includes = check.prepare(out / "src")
    build = cross_compile([*sources, harness], out / "obj", includes, name=check.name)
    code_objects = build.objects_of(sources)
    sizes = size_of(code_objects)
    object_sizes = {Path(o).name: {k: size_of([o])[k] for k in ("flash", "ram")} for o in code_objects}
    stack, stack_fn = max_stack_frame(build.stack_files_of(sources))
    doubles = double_symbols(code_objects)

    rng = np.random.default_rng(seed)
    inputs = np.asarray(check.make_inputs(rng), dtype=np.float32)
    if inputs.ndim != 2 or inputs.shape[1] != check.n_in:
        raise ValueError(f"{check.name}: inputs of shape {inputs.shape}, expected (N, {check.n_in})")
    got, got_status = run_vectors(build.elf, inputs, check.n_out, out / "run")
    ref, ref_status = check.reference(inputs)
    ref = np.asarray(ref, dtype=np.float64)
    finite = np.isfinite(got).all() and np.isfinite(ref).all()
    max_dev = float(np.max(np.abs(got.astype(np.float64) - ref))) if finite else float("inf")
    status_match = bool(np.array_equal(got_status, np.asarray(ref_status)))
    dev64 = over64 = None
    if check.reference64 is not None:
        ok = got_status == 0
        exact = np.asarray(check.reference64(inputs[ok]), dtype=np.float64)
        dist = np.abs(got[ok].astype(np.float64) - exact)
        dev64 = float(np.max(dist, initial=0.0))
        if check.bound64 is not None:
            over64 = float(np.max(dist / np.asarray(check.bound64(inputs[ok]), dtype=np.float64), initial=0.0))

    instr = None
    if count_instructions:
        instr = instructions_per_call(build.elf, inputs[: check.count_inputs], check.n_out, out / "count",
                                      reps=check.count_reps)
    notes = []
    if doubles:
        notes.append(f"double-precision helpers in flight code: {doubles}")
    if not status_match:
        notes.append("status words differ from the host")
    if over64 is not None and not over64 <= 1.0:
        notes.append(f"deviation from the exact reference {over64:.3g} times its bound")
    passed = bool(max_dev <= check.tolerance and status_match and not doubles and (over64 is None or over64 <= 1.0))
    return CheckResult(
        name=check.name, passed=passed, max_dev=max_dev, max_dev_float64=dev64, status_match=status_match,
        n_vectors=int(inputs.shape[0]), flash_bytes=sizes["flash"], ram_bytes=sizes["ram"],
        max_stack_bytes=stack, max_stack_function=stack_fn, double_symbols=doubles,
        instructions_per_call=instr, image=size_of([build.elf]), notes=notes, object_sizes=object_sizes,
        max_dev_over_bound64=over64,
    )


def actor_check(arrays: dict[str, np.ndarray] | None = None, source: str | None = None,
                n_vectors: int = 256) -> FirmwareCheck:
    """The actor: rendered from `arrays` (default: the fixed-seed random actor), checked vs host C.

    The actor's C computes the same bits on every build (its integer layers are exact, its float
    steps fused multiply-adds everywhere: quadgen_actor.c.j2), so the target must equal the host
    exactly (tolerance 0); against the compressed reference it must stay within the derived bound
    (:func:`quadgen.codegen.actor_bound.float_bound`)."""
    if arrays is None:
        arrays = ax.random_actor_arrays(0)
        source = source or "quadgen.deploy.actor_export.random_actor_arrays(seed=0)"
    source = source or "quadgen.deploy.firmware.checks.actor_check"
    host: dict[str, ax.HostActor] = {}

    def prepare(src_dir: Path) -> tuple[list[Path], list[Path]]:
        paths = ax.write_actor_c(arrays, src_dir, source)
        host["actor"] = ax.HostActor.build(src_dir, src_dir.parent / "host")
        return [paths["quadgen_actor.c"]], [src_dir]

    def make_inputs(rng: np.random.Generator) -> np.ndarray:
        obs = (rng.standard_normal((n_vectors, ACTOR.n_in)) * 2.0).astype(np.float32)
        # The last rows exercise the fallback and saturation paths (the count uses the first rows).
        obs[-1, 3] = np.nan
        obs[-2, 0] = np.inf
        obs[-3, 7] = -np.inf
        obs[-4] *= 1e3
        obs[-5, 5] = 3e38
        return obs

    def reference(inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return host["actor"].infer(inputs)

    compressed = compress(arrays)
    return FirmwareCheck(name="actor", adapter=ACTOR, prepare=prepare, make_inputs=make_inputs, reference=reference,
                         tolerance=0.0, count_inputs=4,
                         reference64=lambda x: compressed_forward_numpy(compressed, x),
                         bound64=lambda x: float_bound(compressed, x))


def _generated_c_dir() -> Path:
    return generated_dir() / "c"


def _copy_controller(src_dir: Path) -> list[Path]:
    src_dir.mkdir(parents=True, exist_ok=True)
    gen = _generated_c_dir()
    for name in CONTROLLER_FILES:
        shutil.copyfile(gen / name, src_dir / name)
    return [src_dir / "quadgen_controller.c"]


def controller_check(n_vectors: int = 256) -> FirmwareCheck | None:
    """The generated float controller step on the target vs the same C built for the host.

    Golden vectors from Python (`controller_inputs`); the host reference runs the rendered
    harness_controller.c + generated/c/quadgen_controller.c compiled with the host gcc; the float64
    figure compares with the double host backend (the CasADi model, quadgen.sim.engine.backend "c").
    None while generated/c/quadgen_controller.c does not exist.
    """
    if not (_generated_c_dir() / "quadgen_controller.c").is_file():
        return None
    host: dict[str, HostHarness] = {}

    def prepare(src_dir: Path) -> tuple[list[Path], list[Path]]:
        sources = _copy_controller(src_dir)
        host["ref"] = HostHarness.build(sources, src_dir / CONTROLLER.file_name, [src_dir], CONTROLLER)
        return sources, [src_dir]

    def reference64(inputs: np.ndarray) -> np.ndarray:
        x = CONTROLLER.inputs.unpack(np.asarray(inputs, dtype=np.float64))
        ctrl_next, thrust, aux = load_backend("c").controller_step(x["ctrl_state"], x["x_meas"], x["ref"], x["gains"])
        e_eta = aux[:, [layout.idx(layout.AUX, n) for n in E_ETA]]
        return CONTROLLER.outputs.pack({"T": thrust, "e_eta": e_eta, "ctrl_state_next": ctrl_next})

    return FirmwareCheck(name="controller_step", adapter=CONTROLLER, prepare=prepare,
                         make_inputs=lambda rng: controller_inputs(rng, n_vectors),
                         reference=lambda inputs: host["ref"](inputs), tolerance=1e-5, count_inputs=4,
                         reference64=reference64)


def shipped_observation() -> str:
    """The observation kind generated/c's autopilot computes: the shipped agent's."""
    return default_actor().observation


def autopilot_checks(arrays: dict[str, np.ndarray] | None = None, source: str | None = None,
                     n_vectors: int = 128, observation: str | None = None) -> list[FirmwareCheck]:
    """The autopilot (controller + actor + gain law, quadgen_autopilot.c) on the target vs the host.

    Two checks of the same image: `autopilot_agent_step` (the instruction count over agent steps:
    observation, actor, gain law, controller step) and `autopilot_step` (over the controller steps
    in between: the 400 Hz cost of the autopilot).  ``observation``: the kind the autopilot is rendered
    for (default: :func:`shipped_observation`); another kind's checks carry it in their names.  Empty
    while the generated controller is missing.
    """
    if not (_generated_c_dir() / "quadgen_controller.c").is_file():
        return []
    if arrays is None:
        arrays = ax.random_actor_arrays(0)
        source = source or "quadgen.deploy.actor_export.random_actor_arrays(seed=0)"
    source = source or "quadgen.deploy.firmware.checks.autopilot_checks"
    shipped = shipped_observation()
    kind = observation or shipped
    suffix = "" if kind == shipped else f"_{kind}"

    def make(name: str, agent_first: bool) -> FirmwareCheck:
        host: dict[str, HostHarness] = {}

        def prepare(src_dir: Path) -> tuple[list[Path], list[Path]]:
            paths = apx.stage_sources(src_dir, arrays, actor_source=source, observation=kind)
            sources = [paths[n] for n in ("quadgen_controller.c", "quadgen_actor.c", "quadgen_autopilot.c")]
            host["ref"] = HostHarness.build(sources, src_dir / AUTOPILOT.file_name, [src_dir], AUTOPILOT)
            return sources, [src_dir]

        return FirmwareCheck(name=name, adapter=AUTOPILOT, prepare=prepare,
                             make_inputs=lambda rng: autopilot_inputs(rng, n_vectors, agent_first),
                             reference=lambda inputs: host["ref"](inputs), tolerance=1e-5, count_inputs=4,
                             count_reps=2 if agent_first else 4)

    return [make("autopilot_agent_step" + suffix, True), make("autopilot_step" + suffix, False)]


def default_checks(actor_arrays: dict[str, np.ndarray] | None = None,
                   actor_source: str | None = None) -> list[FirmwareCheck]:
    """Every check `make firmware-check` runs: the actor, the controller step and the autopilot for
    each observation kind, the shipped one first (the last two once generated/c/quadgen_controller.c
    exists).

    `actor_arrays` (the contract's `Actor.export_arrays()` dict) replaces the fixed-seed random actor.
    """
    checks = [actor_check(actor_arrays, actor_source)]
    ctrl = controller_check()
    if ctrl is not None:
        checks.append(ctrl)
    shipped = shipped_observation()
    for kind in (shipped, *(k for k in KINDS if k != shipped)):
        checks.extend(autopilot_checks(actor_arrays, actor_source, observation=kind))
    return checks
