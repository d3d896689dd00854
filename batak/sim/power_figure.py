"""The power curve of ``batak power`` (matplotlib, Agg, saved as the report's figures are)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from batak.analysis.figures import save


def power_figure(result: dict, path: Path) -> list[Path]:
    """Power per N with its Monte-Carlo interval and the target line; PNG and SVG."""
    pts = result["points"]
    n = [p["n"] for p in pts]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.fill_between(n, [p["low"] for p in pts], [p["high"] for p in pts], alpha=0.25,
                    label="95 % Monte-Carlo interval")
    ax.plot(n, [p["power"] for p in pts], "o-", label="power")
    ax.axhline(result["target_power"], ls="--", color="grey", label="target")
    ax.axhline(result["alpha"], ls=":", color="grey", label="alpha")
    ax.set_xticks(n)  # whole subjects, at the Ns simulated
    ax.set_xlabel("subjects (N)")
    ax.set_ylabel("power")
    ax.set_ylim(0, 1)
    size = "population as is" if result["size"] is None else f"size {result['size']:g}"
    ax.set_title(f"{result['effect']} in {result['test']} ({size}), {result['stat_name']} test, "
                 f"{result['studies_per_n']} studies per N", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    return save(fig, Path(path).with_suffix(""))
