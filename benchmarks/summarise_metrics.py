"""The compact copy of an evaluation's metrics.json that the README's tables are rendered from.

``docs/results/paper.json`` (the main job, ``gripstate reproduce --out out/paper``) and
``docs/results/crossval.json`` (``gripstate reproduce --folds 5 ... --out out/cv``) keep of a
run's ``report/metrics.json`` only what ``docs/update_numbers.py`` reads: the protocol, the
dataset's size, the interval settings, per estimator its kind, epochs, per-joint means with
95 % intervals (whole motion and end state) and spread over seeds, the paired comparisons and
the findings' verdicts. Nothing is computed here; every number is copied.

Run:
  python benchmarks/summarise_metrics.py out/paper/report/metrics.json \\
      --command "gripstate reproduce --out out/paper" --out docs/results/paper.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

PARTS = ("whole_motion", "end_state")


def _epochs(est: dict[str, Any]) -> int | None:
    training = (est.get("description") or {}).get("training") or {}
    return ((training.get("config") or {}).get("train") or {}).get("epochs")


def summarise(m: dict[str, Any], command: str) -> dict[str, Any]:
    """The compact summary of metrics.json ``m``, made by ``command``."""
    protocol = dict(m.get("protocol") or {})
    if protocol.get("folds_file"):  # a path of the machine that ran it: the name in --out
        protocol["folds_file"] = Path(protocol["folds_file"]).name
    estimators = {}
    for name, e in m["estimators"].items():
        estimators[name] = {
            "kind": e["kind"],
            **{
                p: {j: {"mean": s["mean"], "ci": s["ci"]} for j, s in e["stats"][p].items()}
                for p in PARTS
            },
            "seeds": {p: e["seeds"][p]["overall"] for p in PARTS},
            "epochs": _epochs(e),
        }
    return {
        "command": command,
        "schema_version": m["schema_version"],
        "protocol": protocol,
        "dataset": {k: m["dataset"][k] for k in ("n_grasps", "n_objects", "n_samples")},
        "config": {k: m["config"][k] for k in ("n_bootstrap", "confidence", "cluster")},
        "joints": m["joints"],
        "estimators": estimators,
        "comparisons": {
            p: [{k: c[k] for k in ("a", "b", "difference", "ci")} for c in m["comparisons"][p]]
            for p in PARTS
        },
        "findings": [
            {k: f[k] for k in ("id", "claim", "status", "summary")} for f in m["findings"]
        ],
        "seconds": m["seconds"],
        # when the evaluation ran and with what: a reader can tell an old table from the code
        "created_utc": m.get("created_utc"),
        "versions": m.get("versions"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("metrics", type=Path, help="an evaluation's report/metrics.json")
    ap.add_argument("--command", required=True, help="the command that made the run")
    ap.add_argument("--out", type=Path, required=True, help="the summary JSON to write")
    a = ap.parse_args()
    summary = summarise(json.loads(a.metrics.read_text(encoding="utf-8")), a.command)
    tmp = a.out.with_name(f".{a.out.name}.tmp")
    tmp.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    tmp.replace(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
