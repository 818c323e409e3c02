"""Every run-derived number in README.md and docs/ is generated from docs/results/*.json."""

from __future__ import annotations

from pathlib import Path

import pytest
from repo_scripts import load_script

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    return load_script("docs/update_numbers.py")


def test_marked_numbers_match_the_committed_results_files():
    tool = _tool()
    assert tool.mismatches() == [], "run: python docs/update_numbers.py"


def test_a_hand_edited_number_is_caught_and_markers_need_their_file():
    tool = _tool()
    res = {
        "crossval": {
            "command": "x",
            "joints": ["joint_1"],
            "estimators": {
                "a": {
                    "kind": "analytical",
                    "whole_motion": {
                        "joint_1": {"mean": 0.2, "ci": [0.1, 0.3]},
                        "overall": {"mean": 0.2, "ci": [0.1, 0.3]},
                    },
                    "end_state": {
                        "joint_1": {"mean": 0.4, "ci": [0.3, 0.5]},
                        "overall": {"mean": 0.4, "ci": [0.3, 0.5]},
                    },
                }
            },
        }
    }
    text = "before <!-- metrics:crossval.table --><!-- /metrics --> after"
    good = tool.render_text(text, res)
    assert "**0.200** [0.100, 0.300]" in good and good.startswith("before ")
    assert tool.render_text(good, res) == good  # stable
    edited = good.replace("0.200", "0.180")
    assert tool.render_text(edited, res) == good  # the file wins over the edit
    with pytest.raises(KeyError, match="needs docs/results/ablation.json"):
        tool.render_text("<!-- metrics:ablation.validation --><!-- /metrics -->", res)
    with pytest.raises(KeyError, match="unknown metrics marker"):
        tool.render_text("<!-- metrics:nope --><!-- /metrics -->", res)


def test_benchmark_cells_judge_their_goals_and_name_their_file():
    tool = _tool()
    meta = {"load_average_1_5_15_before": [1.0, 1.0, 1.0], "nice": -10}
    row = {"seconds": 41.0, "plain_seconds": 40.0, "gflops": 16.0, "goal_seconds": 40.0}
    res = {
        "meta": meta,
        "epochs": 1000,
        "threads": 2,
        "precision": "float32",
        "baseline_epochs": 100,
        "packed": False,
        "matmul_gflops": 300.0,
        "models": {"entire-hand": row},
    }
    text = tool.training_summary(res)
    assert "entire hand 41.0 s (goal 40 s, missed" in text
    assert "packed-sequence baseline not run" in text and "load average 1.0, nice -10" in text
    res["models"]["entire-hand"] = {**row, "seconds": 39.0}
    assert "(goal 40 s, met" in tool.training_summary(res)
    res["epochs"] = 500  # half the goal's epochs: 39 s -> about 78 s at 1000, extrapolated
    assert "about 78 s at 1000 epochs, extrapolated: goal 40 s, missed" in tool.training_summary(
        res
    )
    sim = {
        "meta": meta,
        "bare_mj_steps_per_s": 70e3,
        "one_worker": {"grasps_per_s": 7.6, "real_time_factor": 41.0},
        "dataset": {"grasps": 60, "seconds": 31.0, "workers": 2, "goal_seconds": 30.0},
    }
    assert "in 31.0 s with 2 workers (goal 30 s, missed)" in tool.sim_summary(sim)
    with pytest.raises(KeyError, match="needs benchmarks/results/corpus.json"):
        tool.render_text("<!-- metrics:bench.corpus --><!-- /metrics -->", {})


def test_training_table_judges_its_goal_and_folder_sources_load():
    tool = _tool()
    meta = {"command": "x", "cpu_count": 2, "load_average_1_5_15_before": [1.0], "nice": 0}
    row = {
        "sequences": 41,
        "padded_length": 330,
        "seconds": 39.0,
        "plain_seconds": 38.0,
        "gflops": 6.0,
        "goal_seconds": 40.0,
    }
    res = {
        "meta": meta,
        "epochs": 1000,
        "threads": 2,
        "precision": "float32",
        "baseline_epochs": 100,
        "models": {"entire-hand": row},
    }
    assert "| < 40 s: met |" in tool.training_table(res)
    assert "| not run |" in tool.training_table(res)
    res["epochs"] = 500  # 39 s at 500 epochs: about 78 s at 1000, extrapolated
    assert "< 40 s: about 78 s, extrapolated: missed" in tool.training_table(res)
    assert "goal_grasp_split" in tool.load_results()["docs/results/cycles/"]
    with pytest.raises(KeyError, match="needs docs/results/cycles/"):
        tool.render_text("<!-- metrics:cycles.summary --><!-- /metrics -->", {})


def _sim_res():
    def closing(max_a, mean_a):
        return {
            "finger": "A",
            "max_error_deg": max_a,
            "mean_error_deg": mean_a,
            "final_deg": [70.31, 89.46, -55.08],
            "final_g": 240.0,
        }

    def world(moved, ana, end, ol, bc, ab, missing):
        return {
            "grasps": 60,
            "objects_moved": moved,
            "object_moved_mm_median": 25.4,
            "object_turned_deg_median": 11.4,
            "ground_truth_missing_fraction": missing,
            "estimators": {
                "analytical": {
                    "whole_motion": {
                        "joint_1": 0.1,
                        "joint_2": 0.2,
                        "joint_3": 0.3,
                        "overall": ana,
                    },
                    "end_state": {"overall": end},
                },
                "openloop": {"whole_motion": {"overall": ol}},
            },
            "finger_difference_deg": {"B_vs_C": bc, "A_vs_B": ab},
        }

    nominal = [{**closing([0.47, 0.76, 0.3], [0.2, 0.21, 0.09]), "finger": f} for f in "ABC"]
    return {
        "meta": {
            "command": "python benchmarks/sim_characterise.py",
            "seed": 0,
            "versions": {"mujoco": "4.0.1"},
            "datasets": {"free": "simulated in this run", "fixed": "simulated in this run"},
        },
        "free_closing": {
            "nominal": nominal,
            "dataset": [{**closing([0.9, 2.9, 1.0], [0.4, 1.1, 0.3]), "finger": "B"}],
        },
        "datasets": {
            "free": world(60, 0.236, 0.398, 0.393, 4.56, 12.95, 0.0276),
            "fixed": world(0, 0.150, 0.229, 0.421, 2.39, 12.23, 0.036),
        },
    }


def test_simulator_tables_come_from_the_characterisation_file():
    tool = _tool()
    res = {"sim_characterisation": _sim_res()}
    text = (
        "<!-- metrics:sim.free_closing --><!-- /metrics --> pose "
        "<!-- metrics:sim.free_pose --><!-- /metrics --> "
        "<!-- metrics:sim.dataset --><!-- /metrics --> is "
        "<!-- metrics:sim.free_vs_fixed --><!-- /metrics --> "
        "<!-- metrics:sim.occluded --><!-- /metrics -->"
    )
    good = tool.render_text(text, res)
    assert "| nominal (all three) | 0.47 / 0.76 / 0.30° | 0.20 / 0.21 / 0.09° |" in good
    assert "| dataset seed 0, B | 0.90 / 2.90 / 1.00° | 0.40 / 1.10 / 0.30° |" in good
    assert "(70.3, 89.5, -55.1)° at g = 240" in good
    assert "| 60 / 60 (median 25 mm, 11°) | 0 / 60 |" in good
    assert "| 0.100 / 0.200 / 0.300 / **0.236** | 0.100 / 0.200 / 0.300 / **0.150** |" in good
    assert "| analytical, end state, overall | 0.398 | 0.229 |" in good
    assert "| 4.6°, 12.9° | 2.4°, 12.2° |" in good
    assert "is <!-- metrics:sim.free_vs_fixed -->57 % worse<" in good and "2.8 %" in good
    assert tool.render_text(good.replace("0.398", "0.403"), res) == good
    # nominal fingers that differ get a row each
    res["sim_characterisation"]["free_closing"]["nominal"][2]["max_error_deg"] = [0.5, 0.8, 0.3]
    table = tool.sim_free_closing(res["sim_characterisation"])
    assert "| nominal, C | 0.50 / 0.80 / 0.30° |" in table and "all three" not in table


def test_committed_free_closing_numbers_are_what_the_simulator_gives_now():
    """The free-closing table of docs/simulator.md re-simulated (two closings in the air, a
    fraction of a second): the committed file is not stale against the model."""
    sc = load_script("benchmarks/sim_characterise.py")
    from gripstate.hand import ROBOTIQ_3F
    from gripstate.sim.experiment import ExperimentConfig, hand_variations
    from gripstate.sim.mjcf import ModelParams

    tool = _tool()
    committed = tool.load_results()["sim_characterisation"]
    config = ExperimentConfig(seed=committed["meta"]["seed"])
    fresh = {
        **committed,
        "free_closing": {
            "nominal": sc.free_closing(ModelParams(timestep_s=config.timestep_s)),
            "dataset": sc.free_closing(hand_variations(config, ROBOTIQ_3F)[0]),
        },
    }
    assert tool.sim_free_closing(fresh) == tool.sim_free_closing(committed)
    assert tool.sim_free_pose(fresh) == tool.sim_free_pose(committed)


def test_groundtruth_study_table_rounds_once_and_names_its_settings():
    tool = _tool()
    row = {
        "cam1_rms_deg": 0.0590,
        "cam1_max_deg": 0.33541,
        "cam1_observed": 0.9861,
        "cam2_rms_deg": 0.19823,
        "cam2_max_deg": 0.52496,
        "cam2_observed": 0.9806,
        "fused_rms_deg": 0.0341,
        "fused_max_deg": 0.1175,
        "fused_observed": 1.0,
        "tags_not_calibrated": 0.0,
    }
    res = {
        "command": "python -m gripstate.groundtruth.synthetic --json x.json",
        "defaults": {
            "n_poses": 40,
            "seed": 0,
            "tag_size_m": 0.016,
            "noise_std": 2.0,
            "distance_m": 0.5,
        },
        "versions": {"opencv-python-headless": "5.1.0.95"},
        "studies": [
            {"settings": {}, **row},
            {
                "settings": {"distance_m": 1.0},
                **row,
                "tags_not_calibrated": 2.0,
                "cam2_observed": 0.9861,
            },
        ],
    }
    text = tool.groundtruth_synthetic(res)
    assert "| 16 mm tags, 50 cm, noise 2 | 0.059 / 0.34 | 0.20 / 0.52 | 0.034 / 0.12 | " in text
    assert "| 98–99 % / 100 % |" in text and "| 99 % / 100 % |" in text
    assert "16 mm tags, 100 cm, noise 2 (2 tags not calibrated) |" in text
    marked = "<!-- metrics:groundtruth.synthetic --><!-- /metrics -->"
    good = tool.render_text(marked, {"groundtruth_synthetic": res})
    assert tool.render_text(good.replace("0.059", "0.06"), {"groundtruth_synthetic": res}) == good


def test_script_tables_are_the_scripts_own_output_of_the_loaded_files():
    """The --table output of benchmarks/*.py, rendered from the loaded results (not re-read
    from disk): a changed file changes the docs, a hand edit of the docs is overwritten."""
    import copy

    tool = _tool()
    folder = copy.deepcopy(tool.load_results()["benchmarks/results/"])
    res = {"benchmarks/results/": folder}
    text = "<!-- metrics:twin.live_vs_offline --><!-- /metrics -->"
    good = tool.render_text(text, res)
    first = folder["twin_live_vs_offline"]["results"][0]
    cell = f"| {first['live_error_rad']:.4f} |"
    assert cell in good and good.count("\n| ") >= 3
    assert tool.render_text(good.replace(cell, "| 0.1000 |"), res) == good
    first["live_error_rad"] = 0.1234
    assert "| 0.1234 |" in tool.render_text(text, res)
    label = tool.render_text("<!-- metrics:bench.label_mujoco.table --><!-- /metrics -->", res)
    assert "| sharp | " in label and "| 10 ms | " in label and "Clock offset (sharp)" in label
    del folder["fewshot"]
    with pytest.raises(KeyError, match="needs benchmarks/results/fewshot.json"):
        tool.render_text("<!-- metrics:fewshot.table --><!-- /metrics -->", res)


def test_tables_other_tools_write_are_checked_where_they_stand(tmp_path):
    """docs/networks.md's few-shot and calibration tables carry no metrics markers (their
    scripts write them); a number edited there is still caught."""
    tool = _tool()
    results = tool.load_results()
    assert tool.embedded_mismatches(results) == []
    (tmp_path / "docs").mkdir()
    text = (ROOT / "docs/networks.md").read_text(encoding="utf-8")
    for name in ("fewshot.table", "uncertainty.table"):
        source, fn = tool.RENDERERS[name]
        table = fn(results[source]).strip("\n")
        row = next(line for line in table.splitlines() if line.startswith("| ") and "0." in line)
        edited = row.replace("0.", "9.", 1)
        (tmp_path / "docs/networks.md").write_text(text.replace(row, edited), encoding="utf-8")
        bad = tool.embedded_mismatches(results, tmp_path)
        assert bad == [f"docs/networks.md: {name} (regenerate: {fn.__doc__})"]


def test_randomisation_cells_come_from_randomize_extremes():
    import copy

    tool = _tool()
    res = copy.deepcopy(tool.load_results()["benchmarks/results/randomize_extremes"])
    forces = res["taxel_forces"]
    forces["n=1.5 R_ref=498000"]["f_0.7_n"] = 31.2
    forces["n=3.5 R_ref=100000"]["f_0.7_n"] = 1.94
    assert tool.randomize_exponent(res).startswith("with n = 1.5 a 0.7 reading needs 31 N ")
    assert tool.randomize_corners(res).startswith("from 1.9 N to ")
    res["free_closing"]["free"]["max_error_deg"][2] = 47.6
    assert tool.randomize_distal(res).endswith("and 48° (free)")
    res["free_closing"]["c3=0.5"]["final_deg"] = [70.0, 60.4, -30.2]
    assert tool.randomize_c3(res) == "c3 = 0.5: free closing ends at th2 60°, th3 -30°"


def test_cycles_results_tables_are_what_cycles_tables_prints_from_the_committed_files():
    import subprocess
    import sys

    folder = ROOT / "docs/results/cycles"
    printed = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks/cycles_tables.py"), str(folder)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    text = (folder / "README.md").read_text(encoding="utf-8")
    tables = text.split("## Tables", 1)[1].split("\n## ", 1)[0].strip()
    assert tables == printed, "regenerate: python benchmarks/cycles_tables.py docs/results/cycles"
    assert "goal_grasp_split_300_epochs.json" in printed  # the preset's run is among them


def test_stream_renderers_take_either_order_alone():
    # bench_stream --order blocked (or interleaved) writes only its own results
    tool = _tool()
    row = {"estimator": "entire-hand", "backend": "numba", "p50_us": 5.0, "p99_us": 49.996,
           "p99_us_range": [45.0, 56.0]}  # fmt: skip
    meta = {"steps": 30, "warmup": 3, "repeats": 1, "nice": 0, "torch_threads": 1,
            "default_backend": {"entire-hand": "numba", "gripstate": "numba"}}  # fmt: skip
    part = {"quiet": {"load_average_1min": 0.5, "entire-hand/numba": row,
                      "gripstate/numba": {**row, "estimator": "gripstate", "p99_us": 151.0}}}
    blocked = {"meta": meta, "results_blocked": part}
    text = tool.stream_summary(blocked)
    assert "back to back" in text and "in turn" not in text
    assert "entire-hand (numba) 50.00 µs" in text and "(goal 150, missed)" in text
    assert "| entire-hand | numba |" in tool.stream_table(blocked, "results_blocked")
    with pytest.raises(KeyError, match="--order both"):
        tool.stream_table(blocked)
    interleaved = {"meta": meta, "results": part}
    assert "back to back" not in tool.stream_summary(interleaved)
