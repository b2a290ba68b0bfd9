"""Complete NuttX firmware images with quadgen's module, built beside the stock image of the same
board, and what they use of the board (``quadgen px4 firmware``; docs/firmware_px4.md).

A board is built twice in the px4-tree, each in its own build folder: ``<board>_stock`` (PX4 as it
is) and ``<board>_qg`` (EXTERNAL_MODULES_LOCATION = px4_app, whose ``config_module_list_external``
links ``quadgen_rl`` in).  What the images use is read from the linked ELF and its map file, not
from the compiler's objects: flash is every loaded section whose load address lies in a read-only
region of the map's *Memory Configuration*, RAM every allocated section in a writable region (what
ld's ``--print-memory-usage`` prints), and the module's share is every input section of the map
that the linker kept from the module's archive, by object and by symbol.

GCC 12 turned warnings in a few of PX4 v1.14.0's own files into errors under PX4's ``-Werror``
(``ActuatorEffectivenessRotors.cpp``: dangling-pointer); a compiler launcher written into the
build folder keeps those warnings (:data:`GCC12_RELAXED`).  The fetched PX4 snapshot lacks the CMSIS
table ``gyro_fft`` needs, so for a board whose ``.px4board`` enables ``CONFIG_MODULES_GYRO_FFT`` it is
turned off in that file (:func:`disable_gyro_fft`, reported in the record's ``tree_changes``); only
the optional FFT notch estimator is lost.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadgen.px4.tree import MODULE_NAME, BuildResult, Px4Tree, TreeError, generated_args


@dataclass(frozen=True)
class Board:
    """A NuttX board of PX4 v1.14 that quadgen builds for, with the figures its CPU estimate needs."""

    config: str          # PX4 board config, e.g. px4_fmu-v3_default
    mcu: str
    clock_hz: float      # core clock the board's NuttX config runs (PX4 v1.14 board files)


#: The boards ``quadgen px4 firmware`` knows (a Pixhawk 2/2.1 "fmu-v3" and two STM32H7 Pixhawk 6).
BOARDS: dict[str, Board] = {b.config: b for b in (
    Board("px4_fmu-v3_default", "STM32F427VI, Cortex-M4F", 168e6),
    Board("px4_fmu-v6c_default", "STM32H743II, Cortex-M7", 480e6),
    Board("px4_fmu-v6x_default", "STM32H753II, Cortex-M7", 480e6),
)}
#: Cycles per instruction assumed for the CPU estimate (QEMU counts instructions, not cycles): float
#: code on a Cortex-M4F runs about 1.2-1.6 (VDIV/VSQRT take 14 cycles, loads from flash wait behind
#: the ART cache); the higher end is taken for both cores, so the share is an upper estimate.
CPI_ASSUMED = 1.6
#: The controller's rate on the vehicle (docs/spec.md: 400 Hz IMU and control loop).
RATE_HZ = 400.0
#: Warnings GCC >= 12 raises as errors in PX4 v1.14.0's own sources (and NuttX's: ``irq.h``'s
#: ``primask`` in the STM32H7 UAVCAN driver is -Werror=uninitialized); the launcher keeps them warnings.
GCC12_RELAXED = ("dangling-pointer", "array-bounds", "stringop-overflow", "use-after-free",
                 "maybe-uninitialized", "uninitialized", "stringop-truncation", "address", "stringop-overread")
_GYRO_FFT_TABLE = "src/modules/gyro_fft/CMSIS_5/CMSIS/DSP/Source/CommonTables/arm_common_tables.c"
_FFT_ON = re.compile(r"^CONFIG_MODULES_GYRO_FFT=y$", re.M)


class FirmwareError(TreeError):
    """A firmware build or its size report failed; the message says what and where."""


def board(config: str) -> Board:
    """The :class:`Board` of a PX4 board config, or FirmwareError naming the known ones."""
    try:
        return BOARDS[config]
    except KeyError:
        raise FirmwareError(f"unknown board {config!r} (known: {', '.join(BOARDS)})") from None


def board_file(tree: Px4Tree, config: str) -> Path:
    """``boards/<vendor>/<model>/<label>.px4board`` of a board config such as px4_fmu-v3_default."""
    vendor, _, rest = config.partition("_")
    model, _, label = rest.rpartition("_")
    return tree.src / "boards" / vendor / model / f"{label}.px4board"


def disable_gyro_fft(tree: Px4Tree, config: str) -> str | None:
    """Turn off ``CONFIG_MODULES_GYRO_FFT`` in the board's ``.px4board`` when the tree lacks its CMSIS
    table (it cannot compile without it).  Returns what the board file holds for it then (whether
    changed now, on an earlier run, or by px4-tree), or None when the table is there."""
    path = board_file(tree, config)
    if (tree.src / _GYRO_FFT_TABLE).is_file():
        return None
    text = path.read_text()
    changed = bool(_FFT_ON.search(text))
    if changed:
        path.write_text(_FFT_ON.sub("CONFIG_MODULES_GYRO_FFT=n", text))
    return (f"{path.relative_to(tree.src)}: CONFIG_MODULES_GYRO_FFT=n{' (set now)' if changed else ''}: the tree "
            f"lacks {Path(_GYRO_FFT_TABLE).name}; only the optional FFT notch estimator is lost")


def launcher(build_dir: Path) -> Path:
    """The compiler launcher of :data:`GCC12_RELAXED`, written into ``build_dir``."""
    path = build_dir / "quadgen-gcc-compat"
    flags = " ".join(f"-Wno-error={w}" for w in GCC12_RELAXED)
    text = f'#!/bin/sh\n# quadgen: keep GCC >= 12 warnings in PX4 v1.14.0 sources warnings\nexec "$@" {flags}\n'
    build_dir.mkdir(parents=True, exist_ok=True)
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)
        path.chmod(0o755)
    return path


def build_image(tree: Px4Tree, config: str, build_dir: Path, external: Path | None,
                say: Callable[[str], None] = print, generated_c: Path | None = None) -> BuildResult:
    """Build the whole firmware of ``config`` in ``build_dir`` (``external``: px4_app, or None for stock;
    ``generated_c``: the module compiles this exported C set instead of the package's generated/c)."""
    if shutil.which("arm-none-eabi-gcc") is None:
        raise FirmwareError("arm-none-eabi-gcc not found: `make toolchain` (or apt-get install -y gcc-arm-none-eabi)")
    if shutil.which("genromfs") is None:
        raise FirmwareError("genromfs not found: `make firmware-deps` (or apt-get install -y genromfs)")
    if not (tree.src / "platforms" / "nuttx" / "NuttX" / "nuttx" / ".git").exists():
        raise FirmwareError(f"NuttX is not in {tree.src}: run px4-tree without --sitl-only")
    build_dir = Path(build_dir)
    tool = str(launcher(build_dir))          # (re)written: its flags may have changed since
    cache = build_dir / "CMakeCache.txt"
    m = re.search(r"^CMAKE_CXX_COMPILER_LAUNCHER:\w+=(\S+)", cache.read_text(errors="replace"), re.M) \
        if cache.is_file() else None
    if m and m.group(1) != tool:
        args: tuple[str, ...] = ()     # configured with another launcher (px4-build's own): kept
    else:
        args = (f"-DCMAKE_C_COMPILER_LAUNCHER={tool}", f"-DCMAKE_CXX_COMPILER_LAUNCHER={tool}")
    return tree.build(build_dir, external, say=say, board=config, cmake_args=args + generated_args(generated_c))


def build_name(config: str, kind: str) -> str:
    """The build folder of a board image in the tree: px4_fmu-v3_default, "qg" -> fmu-v3_qg."""
    _, _, rest = config.partition("_")
    model, _, label = rest.rpartition("_")
    return f"{model}{'' if label == 'default' else '-' + label}_{kind}"


def image_paths(build_dir: Path, config: str) -> tuple[Path, Path, Path]:
    """(ELF, map file, .px4 image) of a finished board build."""
    paths = tuple(build_dir / f"{config}{ext}" for ext in (".elf", ".map", ".px4"))
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise FirmwareError(f"{build_dir} has no {', '.join(missing)}: the build did not finish")
    return paths  # type: ignore[return-value]


# --- the linked image -------------------------------------------------------------------------------

_REGION = re.compile(r"^(\S+)\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s*(\S*)\s*$")


def memory_regions(map_text: str) -> dict[str, tuple[int, int, bool]]:
    """The map's *Memory Configuration*: name -> (origin, length, writable)."""
    try:
        block = map_text.split("Memory Configuration", 1)[1].split("Linker script and memory map", 1)[0]
    except IndexError:
        raise FirmwareError("the map file has no Memory Configuration") from None
    out: dict[str, tuple[int, int, bool]] = {}
    for line in block.splitlines():
        m = _REGION.match(line.strip())
        if m and m.group(1) != "*default*":
            out[m.group(1)] = (int(m.group(2), 16), int(m.group(3), 16), "w" in m.group(4))
    if not out:
        raise FirmwareError("the map file's Memory Configuration lists no region")
    return out


_SECTION = re.compile(r"^\s*\d+\s+(\S+)\s+([0-9a-fA-F]+)\s+([0-9a-fA-F]+)\s+([0-9a-fA-F]+)\s+[0-9a-fA-F]+\s+\S+\s*$")


def elf_sections(elf: Path) -> list[tuple[str, int, int, int, str]]:
    """``objdump -h``: (name, size, VMA, LMA, flags) of every section."""
    tool = shutil.which("arm-none-eabi-objdump")
    if tool is None:
        raise FirmwareError("arm-none-eabi-objdump not found (binutils-arm-none-eabi)")
    text = subprocess.run([tool, "-h", str(elf)], capture_output=True, text=True, check=True).stdout
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        m = _SECTION.match(line)
        if m:
            flags = lines[i + 1].strip() if i + 1 < len(lines) else ""
            out.append((m.group(1), int(m.group(2), 16), int(m.group(3), 16), int(m.group(4), 16), flags))
    return out


def memory_usage(sections: list[tuple[str, int, int, int, str]],
                 regions: dict[str, tuple[int, int, bool]]) -> dict[str, int]:
    """Flash and RAM used and available, as ld's --print-memory-usage counts them: a loaded section in
    flash by its load address, an allocated one in RAM by its run address (initialised data: both)."""
    used = dict.fromkeys(regions, 0)
    for _, size, vma, lma, fl in sections:
        if not size or "ALLOC" not in fl:
            continue
        for name, (origin, length, writable) in regions.items():
            addr = vma if writable else lma
            if origin <= addr < origin + length and (writable or "LOAD" in fl):
                used[name] = max(used[name], addr + size - origin)   # the region's high-water mark, as ld's
    return {"flash_used_b": sum(used[n] for n, r in regions.items() if not r[2]),
            "flash_total_b": sum(r[1] for r in regions.values() if not r[2]),
            "ram_used_b": sum(used[n] for n, r in regions.items() if r[2]),
            "ram_total_b": sum(r[1] for r in regions.values() if r[2])}


_INPUT = re.compile(r"^ (\.\S+|COMMON)(?:\s*\n)?\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s+(\S[^\n]*)$", re.M)
_MEMBER = re.compile(r"\(([^()]+)\)$")


def _kind(section: str) -> str | None:
    """text (code, constants), data (initialised variables), bss, or None (debug and other unloaded sections)."""
    if section.startswith((".text", ".rodata", ".ARM.ex")):
        return "text"
    if section.startswith(".data"):
        return "data"
    if section.startswith((".bss", "COMMON")):
        return "bss"
    return None


def module_share(map_text: str, marker: str = MODULE_NAME) -> dict[str, Any]:
    """What the linker kept of the module's archive (its path contains ``marker``): bytes of text
    (code and constants, in flash), data (initialised, flash and RAM) and bss (RAM) by object, and
    every kept symbol with its size (from ``-ffunction-sections``/``-fdata-sections`` input sections)."""
    linked = map_text.split("Linker script and memory map", 1)[-1]
    objects: dict[str, dict[str, int]] = {}
    symbols: list[dict[str, Any]] = []
    for m in _INPUT.finditer(linked):
        section, addr, size, source = m.group(1), int(m.group(2), 16), int(m.group(3), 16), m.group(4).strip()
        if marker not in source or size == 0 or addr == 0:
            continue
        member = _MEMBER.search(source)
        obj = member.group(1) if member else Path(source).name
        kind = _kind(section)
        if kind is None:
            continue
        row = objects.setdefault(obj, {"text": 0, "data": 0, "bss": 0})
        row[kind] += size
        name = section.split(".", 2)[-1] if section.count(".") >= 2 else f"({section})"
        symbols.append({"symbol": name, "section": section.split(".")[1] if section.startswith(".") else section,
                        "object": obj, "kind": kind, "bytes": size})
    symbols.sort(key=lambda s: (-s["bytes"], s["symbol"]))
    _demangle(symbols)
    return {"objects": dict(sorted(objects.items())), "symbols": symbols}


def _demangle(symbols: list[dict[str, Any]]) -> None:
    tool = shutil.which("arm-none-eabi-c++filt") or shutil.which("c++filt")
    mangled = [s for s in symbols if s["symbol"].startswith("_Z")]
    if tool is None or not mangled:
        return
    r = subprocess.run([tool], input="\n".join(s["symbol"] for s in mangled), capture_output=True, text=True,
                       check=False)
    names = r.stdout.splitlines()
    if r.returncode == 0 and len(names) == len(mangled):
        for s, name in zip(mangled, names, strict=True):
            s["symbol"] = name


def archive_undefined(archive: Path) -> list[str]:
    """Undefined symbols of every object of a static library (``nm -u``)."""
    tool = shutil.which("arm-none-eabi-nm")
    if tool is None:
        raise FirmwareError("arm-none-eabi-nm not found (binutils-arm-none-eabi)")
    text = subprocess.run([tool, "-u", str(archive)], capture_output=True, text=True, check=True).stdout
    return sorted({line.split()[-1] for line in text.splitlines() if line.strip().startswith("U ")})


def double_helpers(undefined: list[str]) -> list[str]:
    """The double-precision helpers among undefined symbols (``__aeabi_d*``, ``__*df*``)."""
    return [s for s in undefined if re.match(r"__aeabi_(d|l2d|ui2d|i2d|f2d)|__\w*df\d", s)]


def module_archive(build_dir: Path) -> Path:
    """The module's static library in a board build."""
    found = sorted(build_dir.glob(f"external_modules/**/libmodules__{MODULE_NAME}.a"))
    if not found:
        raise FirmwareError(f"{build_dir}: no libmodules__{MODULE_NAME}.a (was the module linked?)")
    return found[0]
