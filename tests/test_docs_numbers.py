"""Every run-derived number in README.md and docs/ is generated from docs/results/*.json."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("update_numbers", ROOT / "docs/update_numbers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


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
