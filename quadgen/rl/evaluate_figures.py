"""Figures 6 and 7 of an evaluation (:func:`quadgen.rl.evaluate.evaluate`): the error norm and the
agent's gains over time, of the first seed."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from quadgen.model import layout
from quadgen.sim.scoring import figures

__all__ = ["write_figures"]


def _seeds_text(seeds: Sequence[int]) -> str:
    seeds = list(seeds)
    return str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]} (first of {len(seeds)}: {seeds[0]}-{seeds[-1]})"


def write_figures(out_dir: Path, result: dict) -> list[Path]:
    """Figure 6 (error norm, manual vs tuned [vs static]) and figure 7 (the five gains over time), of
    the first seed; titles name the scenario, trajectory, seed, checkpoint and static gains file."""
    logs = result["_logs"]
    out_dir.mkdir(parents=True, exist_ok=True)
    t = logs["manual"].t
    names = {"manual": "manual gains", "static": "static optimum", "tuned": "RL fine-tuned"}
    series = {names[name]: log.agent_err[:, 0] for name, log in logs.items()}
    facts = {"scenario": result["scenario"], "trajectory": Path(result["trajectory"]).name,
             "seed": _seeds_text(result["seeds"]), "checkpoint": Path(result["checkpoint"]).name,
             "static gains": Path(result["static_gains"]).name if result.get("static_gains") else None}
    p6, p7 = out_dir / "fig6_error_norm.png", out_dir / "fig7_gains.png"
    figures.plot_error_norm(t[1:], series, p6, corners=result.get("_corners"),
                            title=figures.title_lines("Figure 6: attitude error norm", **facts))
    figures.plot_gains(t[1:], logs["tuned"].gains[:, 0], list(layout.TUNED_GAINS), p7,
                       title=figures.title_lines("Figure 7: inner-loop gains of the RL agent", **facts),
                       reference=result.get("_manual_tuned"), label="RL fine-tuned", reference_label="manual")
    return [p6, p7]
