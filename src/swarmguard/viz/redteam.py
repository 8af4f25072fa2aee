"""The red-team experiment's figure: what each attacker wins against how often it is caught."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from matplotlib.figure import Figure

from swarmguard.viz.scenario import save_figure

__all__ = ["save_redteam_frontier"]


def save_redteam_frontier(
    summaries: Mapping[str, Mapping[str, float | None]],
    facts: Mapping[str, Mapping[str, object]],
    path: str | Path,
) -> Path:
    """Success against detection, one point per attacker: filled with the countermeasure,
    hollow without it, the evasive attackers of one kind joined in order of margin (those
    without a margin, the scripted ones and the spoofer, as labelled squares), and the chance
    level of the evasive attackers' scenes as a dotted line.

    Args:
        summaries: per attacker, its ``CountermeasureOutcomes.summary()`` (``success_with``,
            ``success_without``, ``success_as_normal``, ``detected``).
        facts: per attacker, ``knows`` (what it knows, ``"scripted"`` for the paper's
            antagonists), ``scenes`` and ``margin``.
        path: the PNG to write.

    Returns:
        The figure's path.
    """
    fig = Figure(figsize=(7.5, 4.6))
    ax = fig.add_subplot()
    families: dict[str, list[str]] = {}
    for name in summaries:
        scripted = facts[name]["knows"] == "scripted" or facts[name]["margin"] is None
        families.setdefault("scripted" if scripted else str(facts[name]["knows"]), []).append(name)
    colours = iter(f"C{k}" for k in range(10))
    for knows, names in families.items():
        if knows == "scripted":
            for name in names:
                figures = summaries[name]
                ax.scatter(figures["detected"], figures["success_with"], marker="s", color="0.4")
                ax.annotate(name, (figures["detected"], figures["success_with"]), fontsize=7,
                            xytext=(3, 3), textcoords="offset points")  # fmt: skip
            continue
        colour = next(colours)
        names = sorted(names, key=lambda n: float(facts[n]["margin"] or 0.0))
        detected = [summaries[n]["detected"] for n in names]
        ax.plot(detected, [summaries[n]["success_with"] for n in names], "o-", color=colour,
                label=f"evasive, knows {knows}: with the countermeasure")  # fmt: skip
        ax.plot(detected, [summaries[n]["success_without"] for n in names], "o--",
                color=colour, mfc="none", label="the same, without it")  # fmt: skip
        for name, x in zip(names, detected, strict=True):
            ax.annotate(f"m{float(facts[name]['margin'] or 0):g}",
                        (x, summaries[name]["success_with"]), fontsize=7, xytext=(3, -9),
                        textcoords="offset points")  # fmt: skip
    chances = {
        str(facts[n]["scenes"]): summaries[n]["success_as_normal"]
        for n in summaries
        if facts[n]["margin"] is not None
    }
    for scenes, chance in chances.items():
        ax.axhline(chance, color="0.3", ls=":", lw=1, label=f"chance, {scenes} scenes")
    ax.set_xlabel("detected (with the countermeasure)")
    ax.set_ylabel("success rate")
    ax.set_xlim(-0.03, 1.03)
    ax.set_ylim(-0.03, 1.03)
    ax.legend(fontsize=7, loc="best", framealpha=0.8)
    ax.set_title("What an attacker wins against how often it is caught", fontsize=10)
    return save_figure(fig, path)
