"""One board's firmware, end to end: build the stock image and the image with quadgen_rl, read what
they use, and leave the images, the .params and the size report in one folder (``quadgen px4
firmware``; quadgen/px4/firmware.py, firmware_record.py; docs/firmware_px4.md)."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from pathlib import Path

from quadgen.io.atomic import write_text
from quadgen.io.jsonout import dumps
from quadgen.model.params import load_params
from quadgen.px4 import firmware as fw
from quadgen.px4.firmware_record import board_row
from quadgen.px4.tree import PX4_APP, Px4Tree


def build_board(tree: Px4Tree, b: fw.Board, out_root: Path, check: dict | None, params_text: str,
                no_stock: bool = False, say: Callable[[str], None] = print, generated_c: Path | None = None) -> dict:
    """Build ``b``'s images (stock and with quadgen_rl, compiled from ``generated_c`` when given: an
    exported C set), copy them with the .params, extras.txt and the size report into
    ``out_root/<board>``, and return the board's row of the record."""
    changes = [c for c in [fw.disable_gyro_fft(tree, b.config)] if c]
    for c in changes:
        say(f"board file: {c}")
    builds: dict[str, dict] = {}
    images: dict[str, dict] = {}
    kinds = (("qg", PX4_APP),) if no_stock else (("stock", None), ("qg", PX4_APP))
    for kind, external in kinds:
        bdir = tree.src / "build" / fw.build_name(b.config, kind)
        t0 = time.monotonic()
        say(f"building {'with quadgen_rl' if external else 'stock'} in {bdir.name}")
        res = fw.build_image(tree, b.config, bdir, external, say, generated_c if external else None)
        builds[kind] = {**res.to_json(), "seconds": round(time.monotonic() - t0, 1)}
        if not res.ok:
            raise fw.FirmwareError(f"{kind} build failed ({'; '.join(res.errors[:3]) or 'see ' + str(res.log)})")
        elf, mapfile, image = fw.image_paths(bdir, b.config)
        usage = fw.memory_usage(fw.elf_sections(elf), fw.memory_regions(mapfile.read_text(errors="replace")))
        images[kind] = {**usage, "image_b": image.stat().st_size, "image": image, "map": mapfile, "dir": bdir}
    qg = images["qg"]
    share = fw.module_share(qg["map"].read_text(errors="replace"))
    doubles = fw.double_helpers(fw.archive_undefined(fw.module_archive(qg["dir"])))
    row = board_row(b, tree.version(qg["dir"]), qg, images.get("stock"), share, doubles, check, changes, builds,
                    load_params().steps_per_agent)
    out = out_root / b.config
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(qg["image"], out / f"quadgen_{b.config}.px4")
    if "stock" in images:
        shutil.copyfile(images["stock"]["image"], out / f"stock_{b.config}.px4")
    write_text(out / "quadgen.params", params_text)
    shutil.copyfile(PX4_APP / "init" / "extras.txt", out / "extras.txt")
    write_text(out / "size_report.json", dumps({**row, "module_symbols": share["symbols"]}, indent=2) + "\n")
    say(f"wrote {out}")
    return row
