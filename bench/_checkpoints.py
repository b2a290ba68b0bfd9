"""What the checkpoint-selection studies share (bench/select_robust.py, bench/select_changes.py): the
selection seeds, which checkpoints of a run they fly, and the rule that picks one."""

from __future__ import annotations

from pathlib import Path

#: The seeds of the selection flights (those of best.pt: disjoint from training, from the static
#: searches' 1000 + i, the robustness matrix's 4e9 + i and the adaptation study's 200 + i).
SELECTION_SEED_BASE = 10_000


def checkpoints_to_fly(run: Path, every: int) -> list[Path]:
    """Every ``every``-th ``ckpt_*.pt`` of the run folder ``run`` and its last one; ``run`` itself when it is
    a checkpoint file; [] when there is none (or ``every`` is below 1)."""
    ckpts = [run] if run.is_file() else sorted(run.glob("ckpt_*.pt"))
    if not ckpts or every < 1:
        return []
    flown = ckpts[every - 1::every]
    if ckpts[-1] not in flown:
        flown.append(ckpts[-1])
    return flown


def choose(rows: list[dict], mean_key: str, worst_key: str, worst_at_most: float) -> dict:
    """The checkpoint with the best (lowest) ``mean_key`` among the rows whose ``worst_key`` is at most
    ``worst_at_most``; if none is, the one with the best ``worst_key``."""
    safe = [r for r in rows if r[worst_key] <= worst_at_most]
    if safe:
        return min(safe, key=lambda r: r[mean_key])
    return min(rows, key=lambda r: r[worst_key])
