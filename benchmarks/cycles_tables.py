"""Markdown tables of issue 12's committed results (docs/results/cycles/*.json), for the docs.

Usage: ``python benchmarks/cycles_tables.py docs/results/cycles`` prints every table the docs
quote, so each number there can be regenerated from a committed file;
``python benchmarks/cycles_tables.py --slim METRICS OUT`` writes the slimmed copy of a
``gripstate evaluate`` metrics.json that this folder keeps (without the per-grasp simulation
provenance and the by-motor-position bins, which the tables do not use).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

DEG = 180 / math.pi


def phase_table(path: Path, title: str) -> None:
    m = json.loads(path.read_text())
    p = m["phases"]
    n, objs = m["dataset"]["n_grasps"], len(m["dataset"]["objects"])
    print(
        f"**{title}** ({n} evaluated grasps of {objs} objects; `{path.name}`), "
        "MAE in degrees [95 %]:\n"
    )
    print("| estimator | " + " | ".join(p["phases"]) + " |")
    print("|---|" + "---|" * len(p["phases"]))
    for name, e in p["estimators"].items():
        cells = [
            f"{e[k]['mae'] * DEG:.2f} [{e[k]['ci'][0] * DEG:.2f}, {e[k]['ci'][1] * DEG:.2f}]"
            for k in p["phases"]
        ]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()


def goal_table(path: Path, title: str) -> None:
    g = json.loads(path.read_text())
    print(
        f"**{title}** (`{path.name}`): closing-only MAE of the network trained on closing "
        f"grasps {g['closing_only_mae_rad'] * DEG:.2f} deg on the same test grasps"
        + (
            f"; best validation MAE of the cycles run {g['best_val_mae_rad']['cycles']:.4f} rad"
            if g.get("best_val_mae_rad", {}).get("cycles") is not None
            else ""
        )
        + "\n"
    )
    print("| phase | MAE, deg | / closing-only [95 %] | <= 1.2 | minus analytical, deg [95 %] |")
    print("|---|---|---|---|---|")
    for k, r in g["phases"].items():
        lo, hi = r["ratio_ci"]
        dlo, dhi = (x * DEG for x in r["minus_analytical_ci"])
        ok = "yes" if r["goal_ratio_met"] else "**no**"
        print(
            f"| {k} | {r['mae_rad'] * DEG:.2f} | {r['ratio_to_closing_only']:.2f} "
            f"[{lo:.2f}, {hi:.2f}] | {ok} | {r['minus_analytical_rad'] * DEG:.2f} "
            f"[{dlo:.2f}, {dhi:.2f}] |"
        )
    print()


def slim(src: Path, dst: Path) -> None:
    """A metrics.json without ``dataset.provenance.grasps`` and every ``by_motor_position``."""

    def drop(x: object) -> object:
        if isinstance(x, dict):
            return {k: drop(v) for k, v in x.items() if k != "by_motor_position"}
        if isinstance(x, list):
            return [drop(v) for v in x]
        return x

    m = json.loads(src.read_text())
    m = drop(m)
    prov = m.get("dataset", {}).get("provenance", {})
    if isinstance(prov, dict):
        prov.pop("grasps", None)
    dst.write_text(json.dumps(m, indent=1) + "\n")


def main() -> None:
    if "--slim" in sys.argv[1:]:
        if len(sys.argv) != 4 or sys.argv[1] != "--slim":
            raise SystemExit("usage: cycles_tables.py --slim METRICS_JSON OUT_JSON")
        slim(Path(sys.argv[2]), Path(sys.argv[3]))
        return
    d = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/results/cycles")
    for name, title in [
        ("eval_cycles_grasp_split.json", "Cycles, grasp split"),
        (
            "eval_cycles_object_split_300_epochs.json",
            "Cycles, object split (unseen objects), gripstate at its preset's 300 epochs, the "
            "paper's networks at 150 (as on the grasp split)",
        ),
        ("eval_cycles_object_split.json", "Cycles, object split (unseen objects), 80 epochs"),
        (
            "eval_cycles_heldout_stiff.json",
            "Cycles of the held-out world mechanism_stiff_linkage (networks trained on the "
            "default world's cycles)",
        ),
        ("analytical_rule_free_old.json", "Analytical, previous opening rule, all 60 cycles"),
        ("analytical_rule_free_new.json", "Analytical, reverse-order opening rule, all 60 cycles"),
        ("analytical_rule_fixed_old.json", "Analytical, previous rule, fixed objects"),
        ("analytical_rule_fixed_new.json", "Analytical, reverse-order rule, fixed objects"),
    ]:
        if (d / name).exists():
            phase_table(d / name, title)
    for name, title in [
        ("goal_grasp_split_300_epochs.json", "Goals, grasp split, the preset's 300 epochs"),
        ("goal_grasp_split.json", "Goals, grasp split, 80 epochs"),
        ("goal_grasp_split_old_cmax.json", "Goals, grasp split, 80 epochs, cmax before 4a84fa2"),
        ("goal_object_split_300_epochs.json", "Goals, object split, the preset's 300 epochs"),
        ("goal_object_split.json", "Goals, object split, 80 epochs"),
    ]:
        if (d / name).exists():
            goal_table(d / name, title)


if __name__ == "__main__":
    main()
