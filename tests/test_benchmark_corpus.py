"""benchmarks/_corpus.py: simulate folders joined into one pretraining corpus."""

from __future__ import annotations

import pytest
from repo_scripts import load_script

from gripstate.dataset import write_dataset


def _corpus():
    return load_script("benchmarks/_corpus.py")


def test_folders_with_the_same_grasp_ids_join_with_prefixed_ids(tmp_path, make_synthetic_dataset):
    jc = _corpus().join_corpora
    a, b = make_synthetic_dataset(n_grasps=3, seed=1), make_synthetic_dataset(n_grasps=2, seed=2)
    assert set(b.grasp_ids) <= set(a.grasp_ids)  # the same OBJECT-N names, as two runs give
    write_dataset(a.frame, tmp_path / "close", a.metadata)
    write_dataset(b.frame, tmp_path / "cycles", b.metadata)
    ds, parts = jc([tmp_path / "close", tmp_path / "cycles"])
    assert len(parts) == 2 and len(ds.grasp_ids) == 5
    assert sorted(ds.grasp_ids) == sorted(
        [f"close-{g}" for g in a.grasp_ids] + [f"cycles-{g}" for g in b.grasp_ids]
    )
    assert len(ds.frame) == len(a.frame) + len(b.frame)
    assert ds.metadata.provenance["parts"] == ["close", "cycles"]
    one, _ = jc([tmp_path / "close"])  # a single folder stays as it is
    assert sorted(one.grasp_ids) == sorted(a.grasp_ids)
    (tmp_path / "x").mkdir()
    write_dataset(b.frame, tmp_path / "x" / "close", b.metadata)
    with pytest.raises(SystemExit, match="share grasp ids and folder names"):
        jc([tmp_path / "close", tmp_path / "x" / "close"])
    write_dataset(b.frame.assign(grasp="other-" + b.frame["grasp"]), tmp_path / "c", b.metadata)
    plain, _ = jc([tmp_path / "close", tmp_path / "c"])  # no id in both: ids kept as they are
    assert sorted(plain.grasp_ids) == sorted([*a.grasp_ids, *(f"other-{g}" for g in b.grasp_ids)])
