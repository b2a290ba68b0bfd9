"""``quadgen px4 firmware``: full NuttX images with quadgen's module for Pixhawk boards, the stock image
of each board beside it, the .params a user loads in QGroundControl, and the size/CPU record
(quadgen/px4/firmware.py, firmware_record.py; docs/firmware_px4.md).

Exit status: 0 every board linked (with and without the module), 1 a build failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from quadgen.deploy.px4_params import qgc_params_text
from quadgen.io.atomic import OutputError, write_text
from quadgen.io.jsonout import dumps
from quadgen.model.params import DEPLOYED, ParamsError, load_controller
from quadgen.px4 import firmware as fw
from quadgen.px4.firmware_record import board_row, merge_record, read_check_report
from quadgen.px4.tree import Px4Tree, TreeError

PROG = "quadgen px4 firmware"
#: The PX4 module's source: px4_app/ of the source checkout this package sits in.
PX4_APP = Path(__file__).resolve().parents[2] / "px4_app"
DEFAULT_CHECK_REPORT = Path("build") / "firmware" / "report.json"


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=PROG, description=(
        "Build complete PX4 v1.14 NuttX firmware with quadgen's module (and the stock image of the same "
        "board beside it) and report flash, RAM and CPU (docs/firmware_px4.md)."))
    p.add_argument("--board", nargs="+", default=["px4_fmu-v3_default"], metavar="CONFIG",
                   help=f"PX4 board configs (known: {', '.join(fw.BOARDS)})")
    p.add_argument("--px4", type=Path, default=os.environ.get("PX4_DIR") or None,
                   help="the px4-tree OUT folder (OUT/px4, OUT/env.sh, OUT/venv); default $PX4_DIR")
    p.add_argument("--out", type=Path, default=Path("build") / "firmware_px4",
                   help="where the images, the .params and each board's size report go")
    p.add_argument("--record", type=Path, default=None,
                   help="merge the boards' rows into this record (bench/results/firmware_boards.json)")
    p.add_argument("--check-report", type=Path, default=DEFAULT_CHECK_REPORT,
                   help="`make firmware-check`'s report.json (instructions for the CPU estimate)")
    p.add_argument("--no-stock", action="store_true", help="do not build the stock image for comparison")
    return p.parse_args(list(argv))


def firmware_main(argv: Sequence[str]) -> int:
    """Entry point of ``quadgen px4 firmware``."""
    a = _parse(argv)
    try:
        boards = [fw.board(b) for b in a.board]
        if a.px4 is None:
            raise fw.FirmwareError("no PX4 tree: give --px4 OUT (a px4-tree folder) or set PX4_DIR")
        tree = Px4Tree(a.px4)
        if not (PX4_APP / "src" / "CMakeLists.txt").is_file():
            raise fw.FirmwareError(f"the PX4 module source {PX4_APP} is missing (a source checkout is needed)")
        params_text = qgc_params_text(load_controller(DEPLOYED), DEPLOYED)
    except (TreeError, ParamsError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    check = read_check_report(a.check_report)
    if check is None:
        print(f"{PROG}: note: no {a.check_report} (run `make firmware-check`): the CPU estimate is left null")
    rows, failed = [], False
    for b in boards:
        try:
            row = _one_board(tree, b, a, check, params_text)
        except (TreeError, OutputError, OSError) as exc:
            print(f"{PROG}: {b.config}: FAILED: {exc}", file=sys.stderr)
            failed = True
            continue
        rows.append(row)
        print(f"{PROG}: {b.config}: image {row['image_b']} B; flash {row['flash_used_b']} / {row['flash_total_b']} B "
              f"(stock {row['stock_flash_used_b']}); module text {row['module_text_b']} + data "
              f"{row['module_data_b']} B (actor weights {row['actor_weights_b']}); CPU at 400 Hz "
              f"{row['cpu_share_400hz_pct']} %")
    if a.record is not None and rows:
        try:
            write_text(a.record, dumps(merge_record(a.record, rows), indent=2) + "\n")
        except OutputError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return 2
        print(f"{PROG}: wrote {a.record}")
    return 1 if failed else 0


def _one_board(tree: Px4Tree, b: fw.Board, a: argparse.Namespace, check: dict | None, params_text: str) -> dict:
    say = lambda msg: print(f"{PROG}: {b.config}: {msg}", flush=True)  # noqa: E731
    changes = [c for c in [fw.disable_gyro_fft(tree, b.config)] if c]
    for c in changes:
        say(f"tree change: {c}")
    builds: dict[str, dict] = {}
    images: dict[str, dict] = {}
    kinds = (("qg", PX4_APP),) if a.no_stock else (("stock", None), ("qg", PX4_APP))
    for kind, external in kinds:
        bdir = tree.src / "build" / fw.build_name(b.config, kind)
        t0 = time.monotonic()
        say(f"building {'with quadgen_rl' if external else 'stock'} in {bdir.name}")
        res = fw.build_image(tree, b.config, bdir, external, say)
        builds[kind] = {**res.to_json(), "seconds": round(time.monotonic() - t0, 1)}
        if not res.ok:
            raise fw.FirmwareError(f"{kind} build failed ({'; '.join(res.errors[:3]) or 'see ' + str(res.log)})")
        elf, mapfile, image = fw.image_paths(bdir, b.config)
        usage = fw.memory_usage(fw.elf_sections(elf), fw.memory_regions(mapfile.read_text(errors="replace")))
        images[kind] = {**usage, "image_b": image.stat().st_size, "image": image, "map": mapfile, "dir": bdir}
    qg = images["qg"]
    share = fw.module_share(qg["map"].read_text(errors="replace"))
    doubles = fw.double_helpers(fw.archive_undefined(fw.module_archive(qg["dir"])))
    row = board_row(b, tree.version(qg["dir"]), qg, images.get("stock"), share, doubles, check, changes, builds)
    out = a.out / b.config
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(qg["image"], out / f"quadgen_{b.config}.px4")
    if "stock" in images:
        shutil.copyfile(images["stock"]["image"], out / f"stock_{b.config}.px4")
    write_text(out / "quadgen.params", params_text)
    shutil.copyfile(PX4_APP / "init" / "extras.txt", out / "extras.txt")
    write_text(out / "size_report.json", dumps({**row, "module_symbols": share["symbols"]}, indent=2) + "\n")
    say(f"wrote {out}")
    return row


if __name__ == "__main__":
    sys.exit(firmware_main(sys.argv[1:]))
