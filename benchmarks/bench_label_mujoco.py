"""`gripstate label` on MuJoCo-rendered tag videos, scored against the simulator's truth.

For each condition (exposure), renders the grasps through the simulated tag rig
(gripstate.sim.tagged: 16 mm tags on both side faces of every link and of the palm, two cameras
50 cm away on either side, 1280x720, f = 1000 px, 30 fps, noise 2 grey levels, MPEG-4 part 2
compression by OpenCV's VideoWriter, codec mp4v: this OpenCV has no H.264 encoder), labels
them with camera 1 alone, camera 2 alone and both (the paper's all-joints-of-a-finger rule and
the per-joint rule), and reports per variant: mean and max absolute joint-angle error (deg)
over the labelled joint values of the rows, the share of joint values labelled over the rows
the frames cover, and a 95 % bootstrap interval of the mean over grasps. On the sharp
condition it also labels with the camera clock shifted by a known offset and --estimate-offset.

Run: MUJOCO_GL=egl python benchmarks/bench_label_mujoco.py [--grasps 6] [--exposure-ms 0 10]
     [--max-frames N] [--json benchmarks/results/label_mujoco.json]
(--max-frames renders only the first N frames of each grasp: its start, approach and contact.)
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from _meta import run_meta, write_json  # noqa: E402

from gripstate.dataset import load_dataset  # noqa: E402
from gripstate.groundtruth.apriltag import load_layout  # noqa: E402
from gripstate.groundtruth.camera import load_camera  # noqa: E402
from gripstate.groundtruth.label import LabelConfig, discover_frames, label_dataset  # noqa: E402
from gripstate.scripts.groundtruth import render_tag_rig  # noqa: E402
from gripstate.sim.experiment import ExperimentConfig  # noqa: E402
from gripstate.sim.tagged import CAMERAS, TagRigParams  # noqa: E402

OBJECTS = ("wooden_block", "soda_can", "baseball", "mustard_bottle", "paperback", "mug")
KNOWN_OFFSET_S = 0.1


def score(labelled, truth, n_frames_t: dict[str, tuple[float, float]]) -> dict:  # noqa: ANN001
    """Errors over the rows between each grasp's first and last frame."""
    hand = labelled.hand
    f = labelled.frame
    q = f[hand.q_columns].to_numpy()
    qt = truth.frame[hand.q_columns].to_numpy()
    per_grasp, errs, labelled_share = [], [], []
    for g, idx in f.groupby("grasp", sort=False).indices.items():
        t = f["t"].to_numpy()[idx]
        lo, hi = n_frames_t[g]
        inside = idx[(t >= lo) & (t <= hi)]
        e = np.degrees(np.abs(q[inside] - qt[inside]))
        errs.append(e[np.isfinite(e)])
        labelled_share.append(np.isfinite(e).mean())
        per_grasp.append(float(np.nanmean(e)) if np.isfinite(e).any() else float("nan"))
    allerr = np.concatenate(errs) if errs else np.zeros(0)
    pg = np.array([v for v in per_grasp if np.isfinite(v)])
    rng = np.random.default_rng(0)
    boot = [float(np.mean(rng.choice(pg, len(pg)))) for _ in range(2000)] if len(pg) > 1 else [0, 0]
    return {
        "mean_deg": float(allerr.mean()) if allerr.size else None,
        "max_deg": float(allerr.max()) if allerr.size else None,
        "labelled": float(np.mean(labelled_share)),
        "mean_deg_ci95_over_grasps": [
            float(np.percentile(boot, 2.5)),
            float(np.percentile(boot, 97.5)),
        ],  # fmt: skip
        "per_grasp_mean_deg": per_grasp,
    }


def run_condition(
    folder: Path, exposure_s: float, n_grasps: int, codec: str, max_frames: int | None = None
) -> dict:
    cfg = ExperimentConfig(objects=OBJECTS[: max(1, min(n_grasps, len(OBJECTS)))],
                           grasps_per_object=max(1, -(-n_grasps // len(OBJECTS))))  # fmt: skip
    params = TagRigParams(exposure_s=exposure_s, codec=codec)
    start = time.perf_counter()
    info = render_tag_rig(folder, cfg, list(range(n_grasps)), params, max_frames=max_frames)
    render_s = time.perf_counter() - start
    ds = load_dataset(folder / "recorded")
    truth = load_dataset(folder / "truth_rows")
    layout = load_layout(folder / "tags.json", ds.hand)
    cams = [load_camera(folder / f"{c}.json") for c in CAMERAS]
    spans = {}
    for g in info["grasps"]:
        t = np.loadtxt(folder / "truth" / f"{g}.csv", delimiter=",", skiprows=1, usecols=0)
        spans[g] = (float(t[0]), float(t[-1]))
    out: dict = {"exposure_ms": 1000 * exposure_s, "grasps": info["grasps"],
                 "max_frames": max_frames,
                 "tags_left_out": info["tags_left_out"], "render_s": render_s}  # fmt: skip
    variants = [("cam1", [0], "finger"), ("cam2", [1], "finger"), ("both", [0, 1], "finger"),
                ("both", [0, 1], "joint")]  # fmt: skip
    for name, which, rule in variants:
        src = [discover_frames(folder / CAMERAS[i], ds.grasp_ids) for i in which]
        config = LabelConfig(rule=rule, min_labelled=0.0)
        start = time.perf_counter()
        frame, report = label_dataset(ds, src, [cams[i] for i in which], layout, config)
        res = score(type(ds)(frame, ds.metadata, ds.source), truth, spans)
        res["label_s"] = time.perf_counter() - start
        out[f"{name}_{rule}"] = res
        print(json.dumps({"exposure_ms": 1000 * exposure_s, "variant": f"{name}_{rule}",
                          **{k: v for k, v in res.items() if k != "per_grasp_mean_deg"}}),
              flush=True)  # fmt: skip
    if exposure_s == 0:
        src = [discover_frames(folder / c, ds.grasp_ids, time_offset_s=-KNOWN_OFFSET_S)
               for c in CAMERAS]  # fmt: skip
        config = LabelConfig(estimate_offset=True, min_labelled=0.0, time_offset_s=-KNOWN_OFFSET_S)
        _, report = label_dataset(ds, src, cams, layout, config)
        est = report.clock_offset
        out["clock_offset"] = {"injected_s": -KNOWN_OFFSET_S, "estimated_s": est["offset_s"],
                               "error_s": est["offset_s"] - KNOWN_OFFSET_S,
                               "frame_period_s": 1 / params.fps}  # fmt: skip
        print(json.dumps(out["clock_offset"]), flush=True)
    return out


def table(paths: list[Path]) -> str:
    """The markdown table of docs/groundtruth.md from metrics files of this script."""
    lines = [
        "| exposure | grasps | variant | mean / max deg | labelled | mean, 95 % CI over grasps |",
        "|---|---|---|---|---|---|",
    ]
    notes: list[str] = []
    names = {"cam1_finger": "camera 1", "cam2_finger": "camera 2",
             "both_finger": "2 cameras", "both_joint": "2 cameras, `--rule joint`"}  # fmt: skip
    for path in paths:
        for c in json.loads(path.read_text())["conditions"]:
            exp = "sharp" if c["exposure_ms"] == 0 else f"{c['exposure_ms']:g} ms"
            for key, label in names.items():
                r = c[key]
                lo, hi = r["mean_deg_ci95_over_grasps"]
                lines.append(
                    f"| {exp} | {len(c['grasps'])} | {label} | {r['mean_deg']:.2f} / "
                    f"{r['max_deg']:.2f} | {100 * r['labelled']:.0f} % | {lo:.2f} to {hi:.2f} |"
                )
            if "clock_offset" in c:
                o = c["clock_offset"]
                notes.append(
                    f"Clock offset ({exp}): frame times shifted by {1000 * o['injected_s']:.0f} "
                    f"ms, `--estimate-offset` finds {1000 * o['estimated_s']:+.1f} ms (error "
                    f"{1000 * o['error_s']:+.1f} ms; one frame: {1000 * o['frame_period_s']:.1f} "
                    "ms)."
                )
    return "\n".join(lines + [""] + notes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", type=Path, nargs="+", help="print the docs table of these files")
    ap.add_argument("--grasps", type=int, default=6)
    ap.add_argument("--exposure-ms", type=float, nargs="+", default=[0.0, 10.0])
    ap.add_argument("--codec", default="mp4v")
    ap.add_argument(
        "--max-frames",
        type=int,
        default=None,
        help="frames rendered per grasp after its 0.5 s pre-roll (default: all)",
    )
    ap.add_argument("--json", "--out", dest="out", type=Path, default=None,
                    help="metrics JSON to write")  # fmt: skip
    args = ap.parse_args()
    if args.table:
        print(table(args.table))
        return
    meta = run_meta(("gripstate", "numpy", "mujoco", "opencv-python-headless"))
    results = {"rig": TagRigParams().__dict__, "conditions": []}
    with tempfile.TemporaryDirectory() as tmp:
        for e in args.exposure_ms:
            folder = Path(tmp) / f"exp{e:g}"
            results["conditions"].append(
                run_condition(folder, e / 1000, args.grasps, args.codec, args.max_frames)
            )
    if args.out is not None:
        write_json(args.out, meta, results)


if __name__ == "__main__":
    main()
