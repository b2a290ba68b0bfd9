"""The deployed actor C (templates/c/quadgen_actor.*.j2) on the host: its compressed weights exactly as
quadgen.codegen.actor_quant stores them, strict build, agreement with the compressed reference and
with the float actor within the derived bounds (quadgen.codegen.actor_bound), non-finite handling
and the accuracy of its own tanh."""

from __future__ import annotations

import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest

from quadgen.codegen import actor_quant as aq
from quadgen.codegen.actor_bound import TANH_MAX_ERROR, float_bound, quantization_bound
from quadgen.codegen.actor_integrity import embedded_digest, parse_arrays
from quadgen.codegen.paths import ROOT
from quadgen.deploy import actor_export as ax

SOURCE = "tests/test_actor_export.py (random actor, seed 0)"


@pytest.fixture(scope="module")
def arrays() -> dict[str, np.ndarray]:
    return ax.random_actor_arrays(0)


@pytest.fixture(scope="module")
def rendered(arrays) -> dict[str, str]:
    return ax.render_actor_c(arrays, SOURCE)


@pytest.fixture(scope="module")
def host(arrays, tmp_path_factory) -> ax.HostActor:
    if shutil.which("gcc") is None:
        pytest.fail("host gcc not found: the actor C is checked with the host compiler (apt-get install gcc)")
    d = tmp_path_factory.mktemp("actor_host")
    ax.write_actor_c(arrays, d / "c", SOURCE)
    return ax.HostActor.build(d / "c", d / "build")


def test_render_deterministic_and_labelled(arrays, rendered):
    again = ax.render_actor_c({k: v.copy() for k, v in arrays.items()}, SOURCE)
    assert set(rendered) == {"quadgen_actor.h", "quadgen_actor.c"}
    for name, text in rendered.items():
        assert again[name].encode() == text.encode(), f"{name} not deterministic"
        first = text.splitlines()[0]
        assert "do not edit" in first and f"templates/c/{name}.j2" in first and SOURCE in first
        for local in (str(ROOT), str(Path.home()), tempfile.gettempdir()):
            assert local not in text, f"{name} names a path of this machine"
        assert text.endswith("\n")
    assert "#define QUADGEN_ACTOR_NUM_PARAMS 18821" in rendered["quadgen_actor.h"]
    assert embedded_digest(rendered["quadgen_actor.h"]) == ("sha256-arrays-v1", aq.compress(arrays).digest)


def test_stored_arrays_read_back_exactly(arrays, rendered):
    """Every array of the C, parsed as C reads it, is bit for bit what the compression stores."""
    got = parse_arrays(rendered["quadgen_actor.c"])
    want = aq.compress(arrays).stored()
    assert set(got) == set(want)
    for name, w in want.items():
        assert got[name].dtype == w.dtype and got[name].shape == w.shape, name
        bits = (lambda a: a.view(np.uint32)) if w.dtype == np.float32 else (lambda a: a)
        assert np.array_equal(bits(got[name]), bits(w)), f"{name} does not round-trip"
    assert aq.compress(arrays).data_bytes() == 11_624  # 2,176 int8 + 16,384 int4 + 512 halves + 314 float32


def test_compression_is_deterministic_and_within_half_a_step(arrays):
    """Rows scaled to their largest weight: every weight within half a step, the largest at +-q_max
    (127 for the int8 layers, 7 for the int4 one); a pure function of the float arrays; an all-zero row
    is exact."""
    c = aq.compress(arrays)
    again = aq.compress({k: v.copy() for k, v in arrays.items()})
    deq = aq.dequantized(c)
    for name, unit in aq.LAYERS.items():
        assert np.array_equal(c.q[name], again.q[name]) and np.array_equal(c.scale[name], again.scale[name])
        assert c.q[name].dtype == np.int8 and np.abs(c.q[name].astype(int)).max() <= aq.q_max(name)
        assert np.all(np.abs(c.q[name].astype(int)).max(axis=1) == aq.q_max(name))
        w = arrays[name].astype(np.float64)
        half = 0.5 * c.scale[name].astype(np.float64)[:, None] * unit
        assert np.all(np.abs(deq[name] - w) <= half * (1 + 1e-6)), name
    zero = {**arrays, "W2": arrays["W2"].copy()}
    zero["W2"][5] = 0.0
    z = aq.compress(zero)
    assert z.scale["W2"][5] == 0.0 and not np.any(z.q["W2"][5]) and np.all(np.isfinite(aq.dequantized(z)["W2"]))


def _sxtb16(word: int, ror: int = 0) -> tuple[int, int]:
    """The Cortex-M4 ``sxtb16``: bytes 0 and 2 of ``word`` rotated right by ``ror``, sign-extended."""
    w = ((word >> ror) | (word << (32 - ror))) & 0xFFFFFFFF if ror else word
    return tuple(((w >> s) & 0xFF) - (256 if (w >> s) & 0x80 else 0) for s in (0, 16))


def test_int4_packing_is_what_the_m4_kernel_unpacks(arrays):
    """The packed W2 read back, and its words multiplied as the assembly kernel does (sxtb16 and smlad
    of each word whole and masked to its high nibbles, emulated on 32-bit words): the exact dot
    products of both rows of each pair with h1 stored in h1_slot order."""
    c = aq.compress(arrays)
    q = c.q["W2"]
    assert np.abs(q.astype(int)).max() == aq.q_max("W2") == 7
    stored = aq.pack_int4(q)
    assert stored.shape == (32, 256) and np.array_equal(aq.unpack_int4(stored, 128), q)
    rng = np.random.default_rng(3)
    h = rng.integers(-32767, 32768, 128)              # h1 in network order
    h_stored = h[aq.h1_slot(np.arange(128))]          # as the C stores it
    hsum = int(h.sum())
    words = stored.view(np.uint8).reshape(32, -1, 4).astype(np.int64)
    words = words[..., 0] | words[..., 1] << 8 | words[..., 2] << 16 | words[..., 3] << 24
    for j in (0, 13, 31):
        e, m = [0, 0], [0, 0]
        for g in range(32):
            ha, hb = h_stored[4 * g: 4 * g + 2], h_stored[4 * g + 2: 4 * g + 4]
            for p in range(2):
                x = int(words[j, 2 * g + p])
                for acc, word in ((e, x), (m, x & 0xF0F0F0F0)):
                    for ror, pair in ((0, ha), (8, hb)):
                        t0, t1 = _sxtb16(word, ror)
                        acc[p] += t0 * int(pair[0]) + t1 * int(pair[1])
        for p in range(2):
            even, odd = 4 * j + 2 * p, 4 * j + 2 * p + 1
            assert m[p] % 16 == 0 and m[p] // 16 == int(q[even].astype(np.int64) @ h)
            assert e[p] - m[p] - aq.INT4_OFFSET * hsum == int(q[odd].astype(np.int64) @ h)


def test_int4_packing_refuses_what_does_not_fit():
    with pytest.raises(ValueError, match="int4"):
        aq.pack_int4(np.full((4, 8), 8, dtype=np.int8))
    with pytest.raises(ValueError, match="int4"):
        aq.pack_int4(np.zeros((4, 10), dtype=np.int8))
    with pytest.raises(ValueError, match="int4"):
        aq.pack_int4(np.zeros((6, 8), dtype=np.int8))


@pytest.mark.parametrize("value", [1.0, -0.0, 0.1, 1e-45, 1.17549435e-38, 3.4028235e38, -2.5e-7, 123456789.0])
def test_c_float_literal_round_trip(value):
    text = ax.c_float(value)
    assert text.endswith("f") and any(ch in text for ch in ".e")
    back = np.float32(float(text[:-1]))
    assert struct.pack("<f", back) == struct.pack("<f", np.float32(value))


def test_nonfinite_parameters_rejected(arrays):
    bad = dict(arrays)
    bad["b2"] = arrays["b2"].copy()
    bad["b2"][3] = np.nan
    with pytest.raises(ValueError):
        ax.render_actor_c(bad, SOURCE)
    with pytest.raises(ValueError):
        ax.render_actor_c({**arrays, "W1": arrays["W1"][:, :11]}, SOURCE)


@pytest.mark.parametrize(("name", "value"), [("W2", 2.4e24), ("obs_scale", -3.0e38), ("env_center", 1.0001e4)])
def test_implausible_parameters_rejected(arrays, name, value):
    """Finite but beyond the plausibility bound (a flipped exponent bit): refused, naming the element."""
    bad = {k: v.copy() for k, v in ax.check_arrays(arrays).items()}
    bad[name].flat[3] = value
    with pytest.raises(aq.ImplausibleWeights, match=rf"{name}\[.*\] = .* beyond the plausibility bound"):
        ax.render_actor_c(bad, SOURCE)
    bad[name].flat[3] = 9999.0  # within the bound: rendered
    assert "quadgen_actor.c" in ax.render_actor_c(bad, SOURCE)


def test_host_matches_compressed_reference_within_bound(arrays, host):
    """10,000 observations (and 2,000 far outside any training range): the C within the derived float
    bound of the compressed reference, and within the quantisation bound of the float actor."""
    for obs in (ax.random_observations(10_000, seed=7), ax.random_observations(2_000, seed=8, spread=50.0)):
        got, status = host.infer(obs)
        assert np.all(status == 0) and np.all(np.abs(got) <= 1.0)
        got = got.astype(np.float64)
        ref = aq.compressed_forward_numpy(arrays, obs)
        fb = float_bound(arrays, obs)
        flt = ax.actor_forward_numpy(arrays, obs)
        qb = quantization_bound(arrays, obs)
        dev, dev_float = np.abs(got - ref), np.abs(got - flt)
        print(f"\nhost C vs compressed reference: max {dev.max():.3g} (bound max {fb.max():.3g}, largest "
              f"share {np.max(dev / fb):.2f}); vs the float actor: max {dev_float.max():.3g} (bound median "
              f"{np.median(qb):.3g}, max {qb.max():.3g})")
        assert np.all(dev <= fb)
        assert np.all(dev_float <= qb + fb)
    assert host.num_params() == ax.num_params(arrays) == 18821


def test_bounds_do_not_hold_for_a_wrong_actor(arrays):
    """Negative control: the bounds are tight enough to catch a scheme that is not the one rendered
    (the float actor is no closer to the compressed bound than its own quantisation allows)."""
    obs = ax.random_observations(2_000, seed=9)
    ref = aq.compressed_forward_numpy(arrays, obs)
    flt = ax.actor_forward_numpy(arrays, obs)
    assert np.any(np.abs(flt - ref) > float_bound(arrays, obs))
    other = aq.compressed_forward_numpy(ax.random_actor_arrays(1), obs)
    assert np.any(np.abs(other - flt) > quantization_bound(arrays, obs))


def test_nonfinite_observations_fall_back_to_zero(host):
    obs = np.tile(ax.random_observations(1, seed=3), (6, 1))
    obs[0, 0] = np.nan
    obs[1, 11] = np.inf
    obs[2, 5] = -np.inf
    obs[3, :] = np.nan
    obs[4, 2] = 3.4e38  # finite, but its normalised value overflows for this seed's scale
    got, status = host.infer(obs)
    assert np.all(np.isfinite(got))
    assert np.all(got[:4] == 0.0) and np.all(status[:4] == ax.STATUS_BAD_INPUT)
    assert status[5] == 0 and np.any(got[5] != 0.0)
    if status[4] != 0:
        assert status[4] == ax.STATUS_BAD_INPUT and np.all(got[4] == 0.0)
    else:
        assert np.all(np.abs(got[4]) <= 1.0)


def test_extreme_finite_observations_stay_finite(arrays, tmp_path):
    """Observations near the float range, of both signs (which made inf - inf in a float layer 1):
    the observation's integers scale with its largest element, so every layer stays finite; the C
    and the reference agree within the bound."""
    unit = {k: v.copy() for k, v in arrays.items()}
    unit["obs_mean"][:] = 0.0
    unit["obs_scale"][:] = 1.0
    ax.write_actor_c(unit, tmp_path / "c", SOURCE)
    h = ax.HostActor.build(tmp_path / "c", tmp_path / "build")
    obs = np.zeros((4, ax.N_OBS), dtype=np.float32)
    obs[0, :2] = (3e38, -3e38)
    obs[1, :] = 3.4e38
    obs[2, 5] = -1e-40  # subnormal, the rest 0
    got, status = h.infer(obs)
    assert np.all(status == 0) and np.all(np.isfinite(got)) and np.all(np.abs(got) <= 1.0)
    ref = aq.compressed_forward_numpy(unit, obs)
    assert np.all(np.abs(got - ref) <= float_bound(unit, obs))


def test_tanhf_accuracy(host):
    x = np.linspace(-12.0, 12.0, 2_000_001, dtype=np.float64).astype(np.float32)
    x = np.concatenate([x, np.float32(2.0) ** -np.arange(1, 130, dtype=np.float32),
                        -(np.float32(2.0) ** -np.arange(1, 130, dtype=np.float32))])
    x = np.concatenate([x, np.random.default_rng(0).uniform(-10.0, 10.0, 2_000_000).astype(np.float32)])
    err = float(np.max(np.abs(host.tanhf(x).astype(np.float64) - np.tanh(x.astype(np.float64)))))
    print(f"\nquadgen_actor_tanhf max abs error vs double tanh: {err:.3g}")
    assert err < TANH_MAX_ERROR  # the bound quadgen.codegen.actor_bound takes
    special = host.tanhf(np.array([np.inf, -np.inf, np.nan, 0.0, 1e30, -1e30], dtype=np.float32))
    assert special[0] == 1.0 and special[1] == -1.0 and np.isnan(special[2])
    assert special[3] == 0.0 and special[4] == 1.0 and special[5] == -1.0


def test_write_actor_c_is_idempotent(arrays, tmp_path):
    paths = ax.write_actor_c(arrays, tmp_path, SOURCE)
    stamp = {n: p.stat().st_mtime_ns for n, p in paths.items()}
    ax.write_actor_c(arrays, tmp_path, SOURCE)
    assert {n: p.stat().st_mtime_ns for n, p in paths.items()} == stamp
    assert Path(paths["quadgen_actor.c"]).read_text() == ax.render_actor_c(arrays, SOURCE)["quadgen_actor.c"]
