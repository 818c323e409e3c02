import json

import numpy as np
import pandas as pd
import pytest

from gripstate.dataset import DatasetError, DatasetMetadata, load_dataset, write_dataset
from gripstate.hand import ROBOTIQ_3F


def _frame(make_synthetic_dataset):
    return make_synthetic_dataset(n_grasps=3).frame


@pytest.mark.parametrize("name", ["ds", "ds.parquet", "ds.csv"])
def test_round_trip_keeps_rows_metadata_and_extra_columns(tmp_path, make_synthetic_dataset, name):
    frame = _frame(make_synthetic_dataset)
    frame["camera_exposure"] = 1.5  # an extra column: kept and ignored
    meta = DatasetMetadata(ground_truth_rate_hz=30.0, provenance={"seed": 7})
    write_dataset(frame, tmp_path / name, meta)
    ds = load_dataset(tmp_path / name)
    pd.testing.assert_frame_equal(
        ds.frame[frame.columns].reset_index(drop=True), frame, check_dtype=False
    )
    assert ds.metadata.provenance == {"seed": 7}
    assert ds.metadata.ground_truth_rate_hz == 30.0
    assert ds.hand == ROBOTIQ_3F


def test_single_parquet_file_carries_its_metadata_inside(tmp_path, make_synthetic_dataset):
    write_dataset(
        _frame(make_synthetic_dataset),
        tmp_path / "x.parquet",
        DatasetMetadata(provenance={"who": "test"}),
    )
    (tmp_path / "x.meta.json").unlink()
    assert load_dataset(tmp_path / "x.parquet").metadata.provenance == {"who": "test"}


def test_csv_without_metadata_uses_the_default_hand(tmp_path, make_synthetic_dataset):
    _frame(make_synthetic_dataset).to_csv(tmp_path / "plain.csv", index=False)
    ds = load_dataset(tmp_path / "plain.csv")
    assert ds.hand == ROBOTIQ_3F and len(ds.grasp_ids) == 3


def test_refused_write_keeps_the_existing_dataset(tmp_path, make_synthetic_dataset):
    good = _frame(make_synthetic_dataset)
    write_dataset(good, tmp_path / "ds", DatasetMetadata())
    bad = good.copy()
    bad.loc[5, "c_A1"] = 3.0
    with pytest.raises(DatasetError, match="c_A1"):
        write_dataset(bad, tmp_path / "ds", DatasetMetadata(), overwrite=True)
    with pytest.raises(DatasetError, match="already exists"):
        write_dataset(good, tmp_path / "ds", DatasetMetadata())
    assert len(load_dataset(tmp_path / "ds").frame) == len(good)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no temporary left behind


def test_overwrite_replaces(tmp_path, make_synthetic_dataset):
    write_dataset(_frame(make_synthetic_dataset), tmp_path / "ds", DatasetMetadata())
    small = make_synthetic_dataset(n_grasps=2, seed=1).frame
    write_dataset(small, tmp_path / "ds", DatasetMetadata(), overwrite=True)
    assert len(load_dataset(tmp_path / "ds").frame) == len(small)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(format="other"), "field 'format'"),
        (lambda d: d.update(format_version=99), "format_version"),
        (lambda d: d.pop("hand"), "missing field 'hand'"),
        (lambda d: d["hand"]["fingers"][0]["joints"][0].pop("lower_rad"), "lower_rad"),
    ],
)
def test_bad_metadata_is_named(tmp_path, make_synthetic_dataset, edit, message):
    write_dataset(_frame(make_synthetic_dataset), tmp_path / "ds", DatasetMetadata())
    path = tmp_path / "ds" / "metadata.json"
    d = json.loads(path.read_text())
    edit(d)
    path.write_text(json.dumps(d))
    with pytest.raises(DatasetError, match="metadata.json") as e:
        load_dataset(tmp_path / "ds")
    assert message in str(e.value)


def test_metadata_that_is_not_json(tmp_path, make_synthetic_dataset):
    write_dataset(_frame(make_synthetic_dataset), tmp_path / "ds", DatasetMetadata())
    (tmp_path / "ds" / "metadata.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        load_dataset(tmp_path / "ds")


def test_sequences_in_order_with_nan_ground_truth(make_synthetic_dataset):
    ds = make_synthetic_dataset(n_grasps=4)
    seqs = ds.sequences()
    assert [s.grasp for s in seqs] == ds.grasp_ids
    last = seqs[-1]
    assert last.q.shape[1:] == (3, 3)
    assert not last.mask[-1, 2].any() and last.mask[-1, 0].all()
    assert np.isfinite(last.g).all()


def test_atomic_output_replaces_whole_or_not_at_all(tmp_path):
    import os
    import stat

    from gripstate.dataset.io import atomic_output, atomic_write_text

    target = tmp_path / "report.md"
    atomic_write_text(target, "first")
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "first"
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask  # not mkstemp's 0600


def test_a_dataset_folder_has_the_modes_of_a_plain_folder(tmp_path, make_synthetic_dataset):
    import os
    import stat

    ds = make_synthetic_dataset(n_grasps=1)
    path = write_dataset(ds.frame, tmp_path / "d", ds.metadata)
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o777 & ~mask  # not mkdtemp's 0700
