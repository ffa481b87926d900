"""The look-ahead study's figure: one column per cycle, one row per figure, one line per N over t_ad
(solid: REG3, dashed: regeneration off), the chosen point of each cycle marked."""

from __future__ import annotations

from pathlib import Path

FIGURES = [("outside_pct", "time outside band (%)"), ("speed_rms_kmh", "speed error RMS (km/h)"),
           ("switches_per_min", "pedal switches per min"), ("fuel_l_per_100km", "fuel (L/100 km)"),
           ("regen_kJ", "regenerated (kJ)")]


def draw(rows: list[dict], best: list[dict], out: Path, formats=("png",)) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cycles = list(dict.fromkeys(r["cycle"] for r in rows))
    steps = sorted(dict.fromkeys(r["steps"] for r in rows))
    regens = list(dict.fromkeys(r["regen"] for r in rows))
    fig, axes = plt.subplots(len(FIGURES), len(cycles), figsize=(3.6 * len(cycles), 2.3 * len(FIGURES)),
                             sharex=True, squeeze=False, constrained_layout=True)
    for j, cycle in enumerate(cycles):
        for i, (key, label) in enumerate(FIGURES):
            ax = axes[i][j]
            for n_index, n in enumerate(steps):
                for regen in regens:
                    line = sorted((r for r in rows if r["cycle"] == cycle and r["steps"] == n and r["regen"] == regen),
                                  key=lambda r: r["t_ad_s"])
                    ax.plot([r["t_ad_s"] for r in line], [r[key] for r in line], color=f"C{n_index}",
                            ls="-" if regen == "reg3" else "--", lw=1.2 if regen == "reg3" else 0.9,
                            label=f"N = {n}" + ("" if regen == "reg3" else " (regen off)"))
            for b in best:
                if b["cycle"] == cycle and b["regen"] == "reg3":
                    ax.plot([b["t_ad_s"]], [b[key]], "k*", ms=9)
            if key == "outside_pct":
                ax.axhline(2.0, color="0.5", lw=0.8, ls=":")
            if key == "switches_per_min":
                ax.axhline(5.0, color="0.5", lw=0.8, ls=":")
            if i == 0:
                ax.set_title(cycle, fontsize=11)
            if j == 0:
                ax.set_ylabel(label, fontsize=9)
            if i == len(FIGURES) - 1:
                ax.set_xlabel("look-ahead time t_ad (s)")
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(handles), fontsize=8)
    paths = []
    for fmt in formats:
        path = Path(out) / f"lookahead.{fmt}"
        fig.savefig(path, dpi=110)
        paths.append(path)
    plt.close(fig)
    return paths
