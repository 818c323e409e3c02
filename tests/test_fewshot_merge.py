"""benchmarks/fewshot.py --merge --baselines: rows carried from an earlier run, and the
unpaired goal comparison they need."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from repo_scripts import load_script

ROOT = Path(__file__).resolve().parents[1]


def _fewshot():
    return load_script("benchmarks/fewshot.py")


def _row(mae: float, half: float) -> dict:
    return {"mae_rad": mae, "ci": [mae - half, mae + half], "fold_means": [mae], "test_grasps": 60}


def test_unpaired_difference_combines_the_two_intervals():
    fs = _fewshot()
    d = fs._unpaired(_row(0.10, 0.0196), _row(0.13, 0.0392))
    assert d["difference"] == pytest.approx(-0.03) and d["paired"] is False
    # standard errors 0.01 and 0.02: half-width 1.96 * sqrt(0.01^2 + 0.02^2)
    h = 1.96 * (0.01**2 + 0.02**2) ** 0.5
    assert d["ci"] == pytest.approx([-0.03 - h, -0.03 + h])


def test_carry_baselines_fills_only_missing_rows_and_marks_them(tmp_path):
    fs = _fewshot()
    old = {
        "pretrained": {"corpus_fingerprint": "old", "corpus_grasps": 700},
        "worlds": {
            "w": {
                "paper_epochs": 100,
                "scratch_epochs": 60,
                "seconds": {"equal-finger": 10.0, "scratch k=12": 2.0, "finetune k=12": 1.0},
                "summary": {
                    "methods": {
                        "analytical": _row(0.30, 0.02),
                        "pretrained k=12": _row(0.50, 0.02),  # the old network: never carried
                        "equal-finger k=48": _row(0.12, 0.02),
                        "entire-hand k=48": _row(0.14, 0.02),
                        "scratch k=12": _row(0.16, 0.02),
                    },
                    "goals": {},
                },
            }
        },
    }
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    new_methods = {"analytical": _row(0.30, 0.02), "pretrained k=12": _row(0.10, 0.01)}
    doc = {
        "worlds": {
            "w": {
                "pool": 48,
                "paper_epochs": None,
                "scratch_epochs": 60,
                "summary": {
                    "methods": new_methods,
                    "goals": {"k0_vs_analytical": None, "k12_vs_best_paper48": None},
                },
            }
        }
    }
    fs.carry_baselines(doc, path)
    w = doc["worlds"]["w"]
    m = w["summary"]["methods"]
    assert sorted(w["carried"]) == ["entire-hand k=48", "equal-finger k=48", "scratch k=12"]
    assert m["pretrained k=12"]["mae_rad"] == 0.10 and "carried_from" not in m["analytical"]
    assert m["equal-finger k=48"]["carried_from"]["pretrained"]["corpus_fingerprint"] == "old"
    assert w["paper_epochs"] == 100 and "finetune k=12" not in w["carried_seconds"]
    g = w["summary"]["goals"]
    assert g["best_paper"] == "equal-finger k=48"
    assert g["k12_vs_best_paper48"]["paired"] is False
    assert g["k12_vs_best_paper48"]["difference"] == pytest.approx(0.10 - 0.12)
    (tmp_path / "new.json").write_text(
        json.dumps(
            {
                **doc,
                "worlds": {
                    "w": {
                        **w,
                        "folds_used": 5,
                        "folds": 5,
                        "finetune": {"epochs": 40},
                        "coverage": {},
                    }
                },
            }
        )
    )
    out = fs.table(tmp_path / "new.json")
    assert "| equal-finger (carried) | 48 |" in out and "| pretrained | 12 | 0.100 |" in out
    assert "(unpaired, from the two intervals)" in out and "pretrained corpus old" in out


def test_the_finetune_preset_holds_the_schedule_chosen_on_validation():
    from gripstate.training import preset

    chosen = json.loads((ROOT / "benchmarks/results/fewshot_choose.json").read_text())["best"]
    tr = preset("finetune").train
    assert (tr.lr, tr.epochs) == (chosen["lr"], chosen["epochs"])
    # and the std inflation fitted with that schedule on the same development data
    doc = json.loads((ROOT / "benchmarks/results/fewshot_choose.json").read_text())
    infl = doc["std_inflation"]
    assert infl["schedule"] == chosen and tr.std_inflation == infl["factor"]
    assert abs(infl["coverage_after"][0] - 0.6827) < abs(infl["coverage_before"][0] - 0.6827)


@pytest.mark.parametrize(
    "ef_mae, expect", [(0.11, "equal-finger k=48"), (0.20, "entire-hand k=48")]
)
def test_a_rerun_paper_network_keeps_its_paired_goal_unless_a_carried_one_is_better(
    tmp_path, ef_mae, expect
):
    fs = _fewshot()
    old = {
        "pretrained": {"corpus_fingerprint": "old"},
        "worlds": {"w": {"paper_epochs": 100, "scratch_epochs": 60, "seconds": {},
                         "summary": {"methods": {"equal-finger k=48": _row(ef_mae, 0.01),
                                                 "entire-hand k=48": _row(0.9, 0.01)},
                                     "goals": {}}}},
    }  # fmt: skip
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    paired = {"difference": -0.02, "ci": [-0.03, -0.01], "paired": True}
    doc = {"worlds": {"w": {"pool": 48, "paper_epochs": 100, "scratch_epochs": 60, "summary": {
        "methods": {"pretrained k=12": _row(0.10, 0.01), "entire-hand k=48": _row(0.12, 0.01)},
        "goals": {"best_paper": "entire-hand k=48", "k12_vs_best_paper48": paired}}}}}  # fmt: skip
    fs.carry_baselines(doc, path)
    w = doc["worlds"]["w"]
    g = w["summary"]["goals"]
    assert w["carried"] == ["equal-finger k=48"]  # the rerun entire-hand row is not replaced
    assert w["summary"]["methods"]["entire-hand k=48"]["mae_rad"] == 0.12
    assert g["best_paper"] == expect
    assert (g["k12_vs_best_paper48"] is paired) == (expect == "entire-hand k=48")


def test_a_row_carried_twice_keeps_the_run_it_came_from_and_the_table_names_each(tmp_path):
    fs = _fewshot()
    first = {"file": "first.json", "pretrained": {"corpus_fingerprint": "older"}}
    old = {
        "pretrained": {"corpus_fingerprint": "same"},
        "worlds": {"w": {"paper_epochs": 100, "scratch_epochs": 60,
                         "seconds": {"scratch k=12": 2.0},
                         "carried_seconds": {"equal-finger": 10.0},
                         "summary": {"methods": {
                             "equal-finger k=48": {**_row(0.12, 0.01), "carried_from": first},
                             "scratch k=12": _row(0.16, 0.02)}, "goals": {}}}},
    }  # fmt: skip
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    doc = {"pretrained": {"corpus_fingerprint": "same"},
           "worlds": {"w": {"pool": 48, "paper_epochs": 100, "scratch_epochs": 60,
                            "folds_used": 5, "folds": 5, "finetune": {"epochs": 40},
                            "coverage": {}, "summary": {
                                "methods": {"analytical": _row(0.3, 0.02),
                                            "pretrained k=12": _row(0.10, 0.01)},
                                "goals": {}}}}}  # fmt: skip
    fs.carry_baselines(doc, path)
    m = doc["worlds"]["w"]["summary"]["methods"]
    assert m["equal-finger k=48"]["carried_from"]["file"] == "first.json"
    assert m["scratch k=12"]["carried_from"]["file"] == str(path)
    assert doc["worlds"]["w"]["carried_seconds"] == {"equal-finger": 10.0, "scratch k=12": 2.0}
    (tmp_path / "new.json").write_text(json.dumps(doc))
    out = fs.table(tmp_path / "new.json")
    assert "equal-finger copied from an earlier run (`first.json`, pretrained corpus older)" in out
    assert f"scratch copied from an earlier run (`{path}`, pretrained corpus same)" in out
    # the same corpus but no record of which network's config: said so, not guessed
    assert "does not record which network's config" in out


def _part(world: str, analytical: list[float], **rows: list[float]) -> dict:
    scores = {"analytical": {"sums": analytical, "counts": [10] * len(analytical)}}
    scores |= {k: {"sums": v, "counts": [10] * len(v)} for k, v in rows.items()}
    return {"world": world, "grasps": 60, "folds": 5, "folds_used": 5, "pool": 48,
            "paper_epochs": 100, "scratch_epochs": 60, "finetune": {"epochs": 40},
            "scores": scores, "fold_means": {k: [0.1] for k in scores}, "coverage": {},
            "seconds": {"equal-finger": 5.0, "finetune k=12": 1.0}}  # fmt: skip


def test_carry_parts_pairs_the_goal_over_the_same_grasps(tmp_path):
    fs = _fewshot()
    ana = [3.0, 2.0, 4.0, 1.0]
    new = _part("w", ana, **{"pretrained k=0": [2.0, 1.0, 3.0, 1.0],
                             "pretrained k=12": [1.0, 1.1, 0.9, 1.2]})
    old = _part("w", ana, **{"equal-finger k=48": [1.2, 1.3, 1.1, 1.4],
                             "pretrained k=12": [9.0, 9.0, 9.0, 9.0]})  # the old network's
    (tmp_path / "new").mkdir()
    (tmp_path / "old").mkdir()
    (tmp_path / "new/w.json").write_text(json.dumps(new))
    (tmp_path / "old/w.json").write_text(json.dumps(old))
    out = tmp_path / "fewshot.json"
    fs.merge([tmp_path / "new/w.json"], out, None, carry=[tmp_path / "old/w.json"])
    w = json.loads(out.read_text())["worlds"]["w"]
    m, g = w["summary"]["methods"], w["summary"]["goals"]
    assert w["carried"] == ["equal-finger k=48"]
    assert m["equal-finger k=48"]["carried_from"]["paired"]
    assert m["pretrained k=12"]["mae_rad"] == pytest.approx(sum(new["scores"]["pretrained k=12"]
                                                                ["sums"]) / 40)
    assert g["best_paper"] == "equal-finger k=48"
    assert g["k12_vs_best_paper48"].get("paired", True) is True
    assert g["k12_vs_best_paper48"]["difference"] == pytest.approx((4.2 - 5.0) / 40)
    assert w["paper_epochs"] == 100 and w["carried_seconds"] == {"equal-finger": 5.0}


def test_carry_parts_refuses_other_test_grasps(tmp_path):
    fs = _fewshot()
    new = _part("w", [3.0, 2.0, 4.0, 1.0], **{"pretrained k=12": [1.0] * 4})
    old = _part("w", [2.0, 3.0, 4.0, 1.0], **{"equal-finger k=48": [1.2] * 4})  # other order
    with pytest.raises(SystemExit, match="not the same test grasps"):
        fs.carry_parts(new, old, "old/w.json")
    assert "equal-finger k=48" not in new["scores"]


def test_carried_scratch_rows_say_whose_config_they_trained():
    fs = _fewshot()
    plain = {"layout": "shared", "residual": None}
    residual = {"layout": "shared", "residual": "analytical"}
    shipped = {"corpus_fingerprint": "c", "network": plain}
    mine = {"pretrained": {"corpus_fingerprint": "c", "network": plain}}
    same = fs._scratch_origin(mine, shipped)
    assert same.startswith("the from-scratch rows take only the shipped network's config")
    other = fs._scratch_origin(
        {"pretrained": {"corpus_fingerprint": "c", "network": residual}}, shipped
    )
    assert "another network's config (residual = 'analytical')" in other
    old = fs._scratch_origin({"pretrained": {"corpus_fingerprint": "old"}}, shipped)
    assert "previous network's shape" in old


def test_carry_parts_refuses_another_networks_scratch_rows_and_mixed_epochs():
    fs = _fewshot()
    ana = [3.0, 2.0, 4.0, 1.0]
    new = _part("w", ana, **{"pretrained k=12": [1.0] * 4})
    new["pretrained"] = {"network": {"residual": None}}
    old = _part("w", ana, **{"scratch k=12": [1.2] * 4})
    old["pretrained"] = {"network": {"residual": "analytical"}}
    with pytest.raises(SystemExit, match="another network's config"):
        fs.carry_parts(new, old, "old/w.json")
    mixed = _part("w", ana, **{"pretrained k=12": [1.0] * 4, "scratch k=3": [1.0] * 4})
    longer = _part("w", ana, **{"scratch k=12": [1.2] * 4})
    longer["scratch_epochs"] = 100
    with pytest.raises(SystemExit, match="one header cannot say both"):
        fs.carry_parts(mixed, longer, "old/w.json")
