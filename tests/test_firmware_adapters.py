"""The flat-array adapters (quadgen/deploy/firmware/adapters.py) come from the layouts: their blocks are
the layouts of quadgen/model/layout.py and the members of the generated C structs, the rendered C reads
and writes every element once at the index the Python side packs it at, it compiles for the host and
the Cortex-M4F, a layout that differs between the description and the C headers does not compile, and
the adapters agree with independent adapters over the same flight code (the codegen target shim, the
autopilot's host shim)."""

from __future__ import annotations

import dataclasses
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen import cbuild
from quadgen.codegen.paths import generated_dir
from quadgen.codegen.target_host import TargetController
from quadgen.deploy import actor_export as ax
from quadgen.deploy import autopilot_export as apx
from quadgen.deploy.firmware import adapter_c, adapters, checks, vectors
from quadgen.deploy.firmware import toolchain as tools
from quadgen.deploy.firmware.adapters import ACTOR, AUTOPILOT, CONTROLLER, HOST_AUTOPILOT, FlatVector
from quadgen.deploy.firmware.host_harness import HostHarness
from quadgen.model import layout

ALL = (ACTOR, CONTROLLER, AUTOPILOT, HOST_AUTOPILOT)
GEN = generated_dir() / "c"
#: C struct type of each struct-valued block prefix (what the generated headers declare).
STRUCT_TYPES = {"quadgen_measurement_t": layout.STATE, "quadgen_reference_t": layout.REF,
                "quadgen_ctrl_state_t": layout.CTRL_STATE, "quadgen_gains_t": layout.GAINS,
                "quadgen_params_t": layout.PARAMS}


def _struct_members(header: str, type_name: str) -> tuple[str, ...]:
    """Member names of `typedef struct { ... } type_name;` in a generated header."""
    body = re.search(r"typedef struct \{([^{}]*)\}\s*" + type_name + ";", header)
    assert body is not None, type_name
    return tuple(re.findall(r"\bfloat\s+(\w+)\s*;", re.sub(r"/\*.*?\*/", "", body.group(1), flags=re.S)))


def test_blocks_are_the_layouts() -> None:
    ins, outs = CONTROLLER.inputs, CONTROLLER.outputs
    assert [ins.block(n).elements for n in ins.names] == [layout.CTRL_STATE, layout.STATE, layout.REF, layout.GAINS]
    assert outs.block("e_eta").elements == tuple(n for n in layout.AUX if n in ("e_phi", "e_theta", "e_psi"))
    assert outs.block("ctrl_state_next").elements == layout.CTRL_STATE
    assert outs.block("T").size == layout.N_MOTORS
    a = AUTOPILOT.inputs
    assert (a.block("meas").elements, a.block("ref").elements, a.block("ctrl_state").elements,
            a.block("k").elements) == (layout.STATE, layout.REF, layout.CTRL_STATE, layout.TUNED_GAINS)
    assert AUTOPILOT.outputs.block("n").size == layout.N_TUNED
    assert ACTOR.n_in == layout.N_OBS == ax.N_OBS and ACTOR.n_out == layout.N_TUNED == ax.N_ACT
    host = {name: vec.blocks[0].elements for name, vec in HOST_AUTOPILOT.vectors if name != "out"}
    assert host == {"meas": layout.STATE, "ref": layout.REF, "params": layout.PARAMS, "gains": layout.GAINS}
    # The Python packing everyone imports is the description's.
    assert (vectors.CONTROLLER_N_IN, vectors.CONTROLLER_N_OUT) == (CONTROLLER.n_in, CONTROLLER.n_out) == (
        layout.N_CTRL + layout.N_STATE + layout.N_REF + layout.N_GAINS, 3 + layout.N_CTRL + layout.N_MOTORS)
    assert (vectors.AUTOPILOT_N_IN, vectors.AUTOPILOT_N_OUT) == (AUTOPILOT.n_in, AUTOPILOT.n_out) == (
        layout.N_STATE + layout.N_REF + layout.N_CTRL + layout.N_TUNED + 3 + 3, 17)
    assert tuple((b.name, b.size) for b in HOST_AUTOPILOT.outputs.blocks) == apx.OUT_FIELDS
    assert apx.N_OUT == sum(k for _, k in apx.OUT_FIELDS) == 25


def test_struct_blocks_are_the_generated_structs() -> None:
    """Every block that copies a whole struct lists that struct's members in the header's order."""
    header = (GEN / "quadgen_controller.h").read_text()
    members = {t: _struct_members(header, t) for t in STRUCT_TYPES}
    assert members == STRUCT_TYPES  # codegen printed the layouts into the structs
    struct_of = {"state": "quadgen_ctrl_state_t", "meas": "quadgen_measurement_t", "ref": "quadgen_reference_t",
                 "gains": "quadgen_gains_t", "s.ctrl": "quadgen_ctrl_state_t", "*m": "quadgen_measurement_t",
                 "*r": "quadgen_reference_t", "h->cfg.params": "quadgen_params_t",
                 "h->cfg.manual": "quadgen_gains_t"}
    seen = 0
    for a in ALL:
        for _, vec in a.vectors:
            for b in vec.blocks:
                if b.extent in struct_of:
                    assert b.elements == members[struct_of[b.extent]], (a.file_name, b.name)
                    seen += 1
    assert seen == 12


@pytest.mark.parametrize("adapter", ALL, ids=lambda a: a.file_name)
def test_rendered_source_is_the_description(adapter: adapters.Adapter) -> None:
    """Each line of the rendered C that touches a vector is the description's element at its index."""
    text = adapter_c.render_adapter(adapter)
    assert text == adapter_c.render_adapter(adapter)  # deterministic
    assert text.startswith("/* autogenerated by") and "do not edit" in text.splitlines()[0]
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    for vname, vec in adapter.vectors:
        v = re.escape(vname)
        reads = {int(k): c for c, k in re.findall(rf"^\s*(\S+) = (?:\(\w+\))?{v}\[(\d+)\]", code, flags=re.M)}
        writes = {int(k): c for k, c in re.findall(rf"^\s*{v}\[(\d+)\] = (?:\(\w+\))?([^;]+);", code, flags=re.M)}
        for index, block, element, c in vec.entries():
            if block.kind == "view":
                assert f"{vname} + {vec.offset(block.name)}" in code
            elif vname == "out":
                assert writes.get(index) == c, (vname, index, element)
            else:
                assert reads.get(index) == c, (vname, index, element)
    assert adapter_c.coverage_errors(adapter, text) == []


def test_coverage_check_finds_a_missing_or_repeated_element() -> None:
    text = adapter_c.render_adapter(CONTROLLER)
    i = layout.N_CTRL + layout.STATE.index("theta")
    assert adapter_c.coverage_errors(CONTROLLER, text.replace(f"    meas.theta = in[{i}];\n", "")) == [
        f"harness_controller.c: in[{i}] (x_meas.theta) occurs 0 times"]
    doubled = text.replace("    out[5] = o.e_theta;\n", "    out[5] = o.e_theta;\n    out[5] = o.e_psi;\n")
    assert adapter_c.coverage_errors(CONTROLLER, doubled) == [
        "harness_controller.c: out[5] (e_eta.e_theta) occurs 2 times"]
    beyond = text + f"float qg_x(const float *in) {{ return in[{CONTROLLER.n_in}]; }}\n"
    assert "outside" in adapter_c.coverage_errors(CONTROLLER, beyond)[0]
    actor = adapter_c.render_adapter(ACTOR)
    assert adapter_c.coverage_errors(ACTOR, actor.replace("in + 0", "in + 1")) != []


def test_flat_vector_packing() -> None:
    vec = AUTOPILOT.inputs
    rng = np.random.default_rng(0)
    parts = {b.name: rng.normal(size=(3, b.size)) for b in vec.blocks}
    rows = vec.pack(parts)
    assert rows.shape == (3, AUTOPILOT.n_in)
    for name, got in vec.unpack(rows).items():
        np.testing.assert_array_equal(got, parts[name])
    assert vec.index("meas", "theta") == layout.idx(layout.STATE, "theta")
    assert vec.index("phase", "phase") == layout.N_STATE + layout.N_REF + layout.N_CTRL + layout.N_TUNED + 3
    np.testing.assert_array_equal(rows[:, vec.slice("k")], parts["k"])
    with pytest.raises(ValueError, match="missing"):
        vec.pack({k: v for k, v in parts.items() if k != "ref"})
    with pytest.raises(ValueError, match="expected"):
        vec.pack({**parts, "ref": parts["ref"][:, :4]})
    with pytest.raises(KeyError, match="not one of"):
        vec.index("meas", "zz")
    with pytest.raises(ValueError, match="repeated"):
        FlatVector((adapters.scalar_block("a", "x"), adapters.scalar_block("a", "y")))


def _stage_flight_code(d: Path) -> list[Path]:
    paths = apx.stage_sources(d, ax.random_actor_arrays(0))
    return [paths[n] for n in ("quadgen_controller.c", "quadgen_actor.c", "quadgen_autopilot.c")]


def _host_compile(src: Path, include: Path, out: Path) -> subprocess.CompletedProcess[str]:
    flags = [f for f in cbuild.FLIGHT_HOST_FLAGS if f not in ("-shared", "-fPIC")]
    return subprocess.run([cbuild.find_compiler(), *flags, f"-I{include}", f"-I{tools.FIRMWARE_DIR}", "-c", str(src),
                           "-o", str(out)], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("adapter", ALL, ids=lambda a: a.file_name)
def test_rendered_adapters_compile_for_host_and_target(adapter: adapters.Adapter, tmp_path: Path) -> None:
    _stage_flight_code(tmp_path)
    src = adapter_c.write_adapter(adapter, tmp_path)
    res = _host_compile(src, tmp_path, tmp_path / "host.o")
    assert res.returncode == 0 and not res.stderr, res.stderr
    if adapter is HOST_AUTOPILOT:
        return  # host only
    missing = tools.missing_tools()
    if missing:
        pytest.fail(f"ARM toolchain missing ({', '.join(missing)}): run `make toolchain`")
    tools.run_tool([tools.CC, *tools.TARGET_CFLAGS, f"-I{tmp_path}", f"-I{tools.FIRMWARE_DIR}", "-c", str(src),
                    "-o", str(tmp_path / "target.o")], cwd=tmp_path)


def _shorter(adapter: adapters.Adapter, vname: str, block: str) -> adapters.Adapter:
    """`adapter` with the last element of one block dropped (a layout that disagrees with the C)."""
    vectors_ = []
    for name, vec in adapter.vectors:
        if name == vname:
            b = vec.block(block)
            short = dataclasses.replace(b, elements=b.elements[:-1], c=b.c[:-1])
            vec = FlatVector(tuple(short if x.name == block else x for x in vec.blocks))
        vectors_.append((name, vec))
    return dataclasses.replace(adapter, vectors=tuple(vectors_))


@pytest.mark.parametrize(("adapter", "vname", "block"), [
    (CONTROLLER, "in", "x_meas"), (CONTROLLER, "out", "T"), (AUTOPILOT, "in", "k"), (ACTOR, "in", "obs"),
    (HOST_AUTOPILOT, "params", "params"), (HOST_AUTOPILOT, "out", "u"),
], ids=lambda x: getattr(x, "file_name", x))
def test_a_layout_disagreement_does_not_compile(adapter: adapters.Adapter, vname: str, block: str,
                                                tmp_path: Path) -> None:
    """Negative control: a description one element short of the C struct or array renders (it covers
    its own vector) but the size check stops the compiler."""
    _stage_flight_code(tmp_path)
    src = adapter_c.write_adapter(_shorter(adapter, vname, block), tmp_path)
    res = _host_compile(src, tmp_path, tmp_path / "bad.o")
    assert res.returncode != 0 and "negative" in res.stderr, res.stderr


@pytest.fixture(scope="module")
def controller_harness(tmp_path_factory) -> HostHarness:
    d = tmp_path_factory.mktemp("ctrl")
    sources = [d / "quadgen_controller.c"]
    for name in checks.CONTROLLER_FILES:
        (d / name).write_bytes((GEN / name).read_bytes())
    return HostHarness.build(sources, adapter_c.write_adapter(CONTROLLER, d), [d], CONTROLLER)


def test_controller_adapter_equals_the_codegen_target_shim(controller_harness: HostHarness) -> None:
    """The rendered harness adapter and codegen's own target shim (generated/c/host) call the same
    controller: on the golden vectors, packed and unpacked by block name, every output is equal."""
    rows = vectors.controller_inputs(np.random.default_rng(3), 64)
    got, status = controller_harness(rows)
    x = CONTROLLER.inputs.unpack(rows.astype(np.float64))
    ctrl_next, thrust, aux, ref_status = TargetController().controller_step(x["ctrl_state"], x["x_meas"], x["ref"],
                                                                           x["gains"])
    out = CONTROLLER.outputs.unpack(got)
    e_eta = aux[:, [layout.idx(layout.AUX, n) for n in adapters.E_ETA]]
    for name, ref in (("T", thrust), ("e_eta", e_eta), ("ctrl_state_next", ctrl_next)):
        np.testing.assert_array_equal(out[name].astype(np.float64), ref.astype(np.float32).astype(np.float64), name)
    np.testing.assert_array_equal(status.astype(np.uint32), ref_status)
    assert np.any(status != 0) and np.any(status == 0)  # nominal and flagged rows both present


@pytest.fixture(scope="module")
def autopilot_harness(tmp_path_factory) -> HostHarness:
    d = tmp_path_factory.mktemp("ap")
    return HostHarness.build(_stage_flight_code(d), adapter_c.write_adapter(AUTOPILOT, d), [d], AUTOPILOT)


@pytest.fixture(scope="module")
def host_autopilot(params) -> apx.HostAutopilot:
    return apx.HostAutopilot.build(ax.random_actor_arrays(0), params)


def test_autopilot_adapter_equals_the_host_shim(autopilot_harness: HostHarness, host_autopilot: apx.HostAutopilot,
                                               params) -> None:
    """The flat harness adapter (state rebuilt from the vector) and the host shim (state kept in the
    handle) over the same autopilot give the same first step after init, field by field."""
    rng = np.random.default_rng(4)
    n = 24
    ctrl_rows = CONTROLLER.inputs.unpack(vectors.controller_inputs(rng, 2 * n)[:n].astype(np.float64))
    meas, ref = ctrl_rows["x_meas"], ctrl_rows["ref"]
    enabled = (np.arange(n) % 3 != 0).astype(float)
    rows = AUTOPILOT.inputs.pack({
        "meas": meas, "ref": ref, "ctrl_state": np.zeros((n, layout.N_CTRL)),
        "k": np.tile(params.gains.tuned(), (n, 1)), "e_eta": np.zeros((n, 3)), "phase": np.zeros(n),
        "actor_enabled": enabled, "has_e_eta": np.zeros(n)}, dtype=np.float32)
    got, status = autopilot_harness(rows)
    fields = AUTOPILOT.outputs.unpack(got)
    for i in range(n):
        host_autopilot.configure(params, actor_enabled=bool(enabled[i]))
        st, out = host_autopilot.step(rows[i, AUTOPILOT.inputs.slice("meas")], rows[i, AUTOPILOT.inputs.slice("ref")])
        assert st == int(status[i]), i
        for name in AUTOPILOT.outputs.names:
            np.testing.assert_array_equal(fields[name][i], out[name].astype(np.float32), f"{name} of row {i}")
    assert np.any(fields["n"] != 0.0)  # the actor ran: the comparison covers n and k, not only zeros


def test_host_shim_run_equals_consecutive_steps(host_autopilot: apx.HostAutopilot, params) -> None:
    """run() strides the measurement, the full reference and out by the layouts' sizes."""
    rng = np.random.default_rng(6)
    steps = params.steps_per_agent * 2 + 3
    meas = np.zeros((steps, layout.N_STATE))
    meas[:, 2] = -2.0 + rng.normal(0, 0.05, steps)
    meas[:, 6:9] = rng.normal(0, 0.02, (steps, 3))
    ref = np.zeros((steps, layout.N_REF))
    ref[:, 0:3] = rng.normal(0, 0.3, (steps, 3)) + [0.0, 0.0, -2.0]
    ref[:, 3] = rng.normal(0, 0.1, steps)
    ref[:, 4:] = rng.normal(0, 0.2, (steps, layout.N_REF - 4))
    host_autopilot.configure(params)
    out, status = host_autopilot.run(meas, ref)
    host_autopilot.configure(params)
    for j in range(steps):
        st, fields = host_autopilot.step(meas[j], ref[j])
        assert st == int(status[j])
        for name, value in apx.unpack_out(out[j]).items():
            np.testing.assert_array_equal(value, fields[name], f"{name} at step {j}")
