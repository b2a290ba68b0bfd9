"""``quadgen px4 firmware``: the size report read from a linked image's map file and section table,
the record's rows, the board tweaks and the command's refusals (no PX4 tree needed; the real builds
are `make firmware-px4`, docs/firmware_px4.md)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from quadgen.px4 import firmware as fw
from quadgen.px4.firmware_record import board_row, cpu_share_pct, merge_record

# A map file cut down from a real px4_fmu-v3_default link (PX4 v1.14.0 with quadgen_rl): the discarded
# sections come first (address 0: not linked), then the memory configuration, then what was kept.
MAP = """\
Discarded input sections

 .text.quadgen_unused
                0x00000000       0x40 ext/libmodules__quadgen_rl.a(quadgen_controller.c.obj)

Memory Configuration

Name             Origin             Length             Attributes
flash            0x08004000         0x001fc000         xr
sram             0x20000000         0x00030000         xrw
ccsram           0x10000000         0x00010000         xrw
*default*        0x00000000         0xffffffff

Linker script and memory map

.text           0x08004000   0x1dd670
 .text.quadgen_actor_infer
                0x0802384c      0x898 ext/libmodules__quadgen_rl.a(quadgen_actor.c.obj)
 .text._ZN9QuadgenRl3RunEv
                0x08023000      0x5a0 ext/libmodules__quadgen_rl.a(QuadgenRl.cpp.obj)
 .text.other    0x08030000      0x100 src/libmodules__mc_att_control.a(mc_att_control_main.cpp.obj)
 .rodata.quadgen_actor_w2
                0x0817dff0    0x10000 ext/libmodules__quadgen_rl.a(quadgen_actor.c.obj)
 .data._ZN9QuadgenRl5_instE
                0x20000010        0x4 ext/libmodules__quadgen_rl.a(QuadgenRl.cpp.obj)
 .bss.qg_state  0x20001000       0x20 ext/libmodules__quadgen_rl.a(quadgen_modes.c.obj)
 .debug_info    0x00000000     0x9999 ext/libmodules__quadgen_rl.a(quadgen_actor.c.obj)
"""


def test_memory_regions_from_the_map():
    r = fw.memory_regions(MAP)
    assert r["flash"] == (0x08004000, 0x1FC000, False)
    assert r["sram"][2] and r["ccsram"][2] and "*default*" not in r


def test_memory_usage_counts_like_ld_print_memory_usage():
    """Flash: loaded sections by load address (initialised data too); RAM: allocated sections by run
    address; each region's high-water mark.  Figures of the real stock fmu-v3 link: ld printed
    flash 1958929 B and sram 28872 B."""
    regions = fw.memory_regions(MAP)
    sections = [(".text", 0x1DD670, 0x08004000, 0x08004000, "CONTENTS, ALLOC, LOAD, READONLY, CODE"),
                (".init_section", 0x164, 0x081E1670, 0x081E1670, "CONTENTS, ALLOC, LOAD, DATA"),
                (".ARM.exidx", 0x8, 0x081E17D4, 0x081E17D4, "CONTENTS, ALLOC, LOAD, READONLY, DATA"),
                (".data", 0xC35, 0x20000000, 0x081E17DC, "CONTENTS, ALLOC, LOAD, DATA"),
                (".bss", 0x6488, 0x20000C40, 0x081E2411, "ALLOC"),
                (".debug_info", 0x18ECEC4, 0, 0, "CONTENTS, READONLY, DEBUGGING")]
    u = fw.memory_usage(sections, regions)
    assert u["flash_used_b"] == 0x081E17DC + 0xC35 - 0x08004000 == 1958929
    assert u["ram_used_b"] == 0x20000C40 + 0x6488 - 0x20000000 == 28872
    assert u["flash_total_b"] == 2080768 and u["ram_total_b"] == 0x30000 + 0x10000


def test_module_share_counts_only_what_the_linker_kept_of_the_module():
    share = fw.module_share(MAP)
    objs = share["objects"]
    assert objs["quadgen_actor.c.obj"] == {"text": 0x898 + 0x10000, "data": 0, "bss": 0}   # no debug, no discarded
    assert objs["QuadgenRl.cpp.obj"] == {"text": 0x5A0, "data": 4, "bss": 0}
    assert objs["quadgen_modes.c.obj"]["bss"] == 0x20
    assert "mc_att_control_main.cpp.obj" not in objs and "quadgen_controller.c.obj" not in objs
    top = share["symbols"][0]
    assert (top["symbol"], top["section"], top["bytes"]) == ("quadgen_actor_w2", "rodata", 0x10000)


def test_board_row_fields_and_cpu_estimate():
    share = fw.module_share(MAP)
    image = {"image_b": 1_800_000, "flash_used_b": 2_000_000, "flash_total_b": 2_080_768, "ram_used_b": 29_000,
             "ram_total_b": 262_144}
    check = {"instr_autopilot_agent_step": 42000.0, "instr_autopilot_step": 5400.0, "instr_actor": 33000.0,
             "max_stack_bytes": 608, "checks": {}}
    row = board_row(fw.board("px4_fmu-v3_default"), "v1.14.0", image, {**image, "flash_used_b": 1_958_929},
                    share, [], check, [], {})
    for key in ("board", "linked", "image_b", "flash_used_b", "flash_total_b", "ram_used_b", "ram_total_b",
                "stock_flash_used_b", "module_text_b", "module_data_b", "actor_weights_b", "cpu_share_400hz_pct"):
        assert key in row
    assert row["actor_weights_b"] == 0x10000            # the actor object's read-only data
    assert row["module_text_b"] == 0x898 + 0x10000 + 0x5A0 and row["module_data_b"] == 4
    mean = (19 * 5400 + 42000) / 20            # the actor once every 20 periods (0.05 s at 400 Hz)
    assert row["cpu_share_400hz_pct"] == pytest.approx(100 * mean * fw.CPI_ASSUMED * 400 / 168e6, abs=1e-3)
    assert row["cpu_estimate"]["worst_period_pct"] == pytest.approx(100 * 42000 * fw.CPI_ASSUMED * 400 / 168e6,
                                                                    abs=1e-3)
    assert cpu_share_pct(None, 168e6) is None


def test_merge_record_replaces_a_board_and_keeps_the_others(tmp_path):
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"boards": [{"board": "a", "x": 1}, {"board": "b", "x": 1}]}))
    out = merge_record(path, [{"board": "b", "x": 2}])
    assert out == {"boards": [{"board": "a", "x": 1}, {"board": "b", "x": 2}]}


def test_board_names_and_folders():
    assert fw.build_name("px4_fmu-v3_default", "qg") == "fmu-v3_qg"
    assert fw.build_name("px4_fmu-v6c_bootloader", "stock") == "fmu-v6c-bootloader_stock"
    with pytest.raises(fw.FirmwareError, match="unknown board"):
        fw.board("px4_fmu-v9_default")


class _Tree:
    def __init__(self, src):
        self.src = src


def test_gyro_fft_turned_off_only_when_its_table_is_missing(tmp_path):
    f = tmp_path / "boards" / "px4" / "fmu-v6c" / "default.px4board"
    f.parent.mkdir(parents=True)
    f.write_text("CONFIG_MODULES_GPS=y\nCONFIG_MODULES_GYRO_FFT=y\n")
    note = fw.disable_gyro_fft(_Tree(tmp_path), "px4_fmu-v6c_default")
    assert "CONFIG_MODULES_GYRO_FFT=n" in f.read_text() and "GYRO_FFT=y" not in f.read_text()
    assert note and "fmu-v6c" in note and "set now" in note
    again = fw.disable_gyro_fft(_Tree(tmp_path), "px4_fmu-v6c_default")          # already off: still said
    assert again and "set now" not in again and "GYRO_FFT=n" in again
    table = tmp_path / "src/modules/gyro_fft/CMSIS_5/CMSIS/DSP/Source/CommonTables/arm_common_tables.c"
    table.parent.mkdir(parents=True)
    table.write_text("")
    f.write_text("CONFIG_MODULES_GYRO_FFT=y\n")
    assert fw.disable_gyro_fft(_Tree(tmp_path), "px4_fmu-v6c_default") is None     # the table is there


def test_double_helpers_are_found():
    assert fw.double_helpers(["__aeabi_f2d", "__aeabi_fadd", "__aeabi_dmul", "memcpy", "__adddf3"]) == \
        ["__aeabi_f2d", "__aeabi_dmul", "__adddf3"]


@pytest.mark.parametrize("args, text", [
    (["--board", "px4_fmu-v9_default"], "unknown board"),
    (["--px4", "/nonexistent/tree"], "not a px4-tree OUT folder"),
])
def test_firmware_command_refuses_bad_input_in_one_line(args, text):
    r = subprocess.run([sys.executable, "-m", "quadgen", "px4", "firmware", *args], capture_output=True, text=True,
                       env={"PATH": "/usr/bin:/bin", "PX4_DIR": ""}, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("quadgen px4 firmware: error:") and text in lines[0]


def test_firmware_help_needs_no_tree():
    r = subprocess.run([sys.executable, "-m", "quadgen", "px4", "firmware", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and "--board" in r.stdout
