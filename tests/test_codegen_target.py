"""The embedded controller C: strict C99 on the host compiler, single precision only on the Cortex-M4F
(no soft-double helper in the object), no heap, no mutable globals, a small stack frame."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from quadgen.codegen.paths import generated_dir

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion", "-Wconversion", "-Wshadow"]
ARM = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-O2"]
#: Every external symbol the target object may need: single-precision libm only.
ALLOWED_UNDEFINED = {
    "sinf", "cosf", "tanf", "sqrtf", "fabsf", "fminf", "fmaxf", "atan2f", "asinf", "acosf", "atanf", "expf",
    "logf", "powf", "tanhf", "sinhf", "coshf", "floorf", "ceilf", "fmodf", "copysignf", "hypotf", "log1pf",
    "expm1f",
}

GEN = generated_dir() / "c"
CONTROLLER = GEN / "quadgen_controller.c"


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found: run `make toolchain` (Debian: gcc-arm-none-eabi, libnewlib-arm-none-eabi)")
    return path


def _run(cmd: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300, check=False)


@pytest.mark.parametrize("extra", [[], ["-O2"], ["-O2", "-fsingle-precision-constant"]])
def test_target_c_compiles_warning_free_on_the_host(tmp_path: Path, extra: list[str]) -> None:
    res = _run([_tool("gcc"), *STRICT, *extra, "-c", str(CONTROLLER), "-o", str(tmp_path / "c.o")])
    assert res.returncode == 0 and not res.stderr, res.stderr


@pytest.mark.parametrize("src", ["host/quadgen_host.c", "host/quadgen_target_shim.c"])
def test_host_c_compiles_warning_free(tmp_path: Path, src: str) -> None:
    res = _run([_tool("gcc"), *STRICT, "-O1", "-c", str(GEN / src), "-o", str(tmp_path / "h.o")])
    assert res.returncode == 0 and not res.stderr, res.stderr


def test_target_source_is_single_precision() -> None:
    for path in (CONTROLLER, GEN / "quadgen_controller.h"):
        text = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
        assert not re.search(r"\bdouble\b", text), f"{path.name} mentions double"
        literals = re.findall(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)([fF]?)", text)
        assert literals and all(suffix for _, suffix in literals), [lit for lit, s in literals if not s][:5]
        for call in ("sin", "cos", "sqrt", "fabs", "fmin", "fmax", "atan2", "tan"):
            assert not re.search(rf"\b{call}\(", text), f"{path.name} calls double {call}()"


@pytest.fixture(scope="module")
def arm_object(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("arm")
    obj = out / "quadgen_controller.o"
    res = _run([_tool("arm-none-eabi-gcc"), *ARM, *STRICT, "-fstack-usage", "-c", str(CONTROLLER), "-o", str(obj)],
               cwd=out)
    assert res.returncode == 0 and not res.stderr, res.stderr
    return obj


def test_arm_object_has_no_soft_double(arm_object: Path) -> None:
    nm = _run([_tool("arm-none-eabi-nm"), str(arm_object)])
    assert nm.returncode == 0, nm.stderr
    symbols = [line.split() for line in nm.stdout.splitlines() if line.strip()]
    names = {s[-1] for s in symbols}
    soft = sorted(n for n in names if n.startswith("__aeabi_d") or n == "__aeabi_f2d")
    assert not soft, f"soft-float double helpers in the target object: {soft}"
    undefined = {s[-1] for s in symbols if s[0] == "U"}
    extra = undefined - ALLOWED_UNDEFINED
    assert not extra, f"unexpected external symbols (heap? double?): {extra}"
    defined = [s for s in symbols if s[0] != "U"]
    assert all(s[-1].startswith("quadgen_") for s in defined), defined
    assert all(s[1] in "Tt" for s in defined), f"data or bss symbols (mutable globals?): {defined}"


def test_arm_sizes_and_stack(arm_object: Path, capsys: pytest.CaptureFixture[str]) -> None:
    size = _run([_tool("arm-none-eabi-size"), str(arm_object)])
    assert size.returncode == 0, size.stderr
    text, data, bss = (int(v) for v in size.stdout.splitlines()[1].split()[:3])
    with capsys.disabled():
        print(f"\n[arm-none-eabi-size] quadgen_controller.o: text {text} B, data {data} B, bss {bss} B")
    assert data == 0 and bss == 0 and text < 64 * 1024
    usage = arm_object.with_suffix(".su").read_text()
    frames = {line.split("\t")[0].rsplit(":", 1)[-1]: int(line.split("\t")[1]) for line in usage.splitlines()}
    assert frames and max(frames.values()) <= 2048, frames
    assert all("static" in line for line in usage.splitlines()), usage
