"""Bags in: a simulated session written with rosbags' own writers (ROS 2 MCAP and sqlite3,
ROS 1) and imported back; bad bags give one line naming bag and topic, exit 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

import ros_testlib as lib  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from gripstate.cli import app  # noqa: E402
from gripstate.dataset import load_dataset  # noqa: E402
from gripstate.ros.bags import SCISSOR_COLUMN, BagError, BagImportConfig, import_bag  # noqa: E402
from gripstate.sim.experiment import ExperimentConfig, simulate  # noqa: E402

HAND = lib.HAND
G_TOL = 1.5  # counts
C_TOL = 0.05
# q: the joint states arrive at 50 Hz, 7 ms off the rows; linear interpolation between two
# of them is what align_to_rows does, so the import may differ from the simulated value at the
# row by the curvature of the motion over one interval. 0.01 rad (0.6 deg) is the tolerance,
# about the AprilTag ground truth's own accuracy (0.5 deg, the seed paper).
Q_TOL = 0.01


@pytest.fixture(scope="module")
def session() -> lib.Session:
    ds = simulate(
        ExperimentConfig(objects=("wooden_block",), grasps_per_object=2, seed=0), progress=False
    )
    return lib.session_from(ds)


def _reference_at(s: lib.Session, t_ns: np.ndarray) -> tuple[np.ndarray, ...]:
    """The session's g, c, q at the given bag times (linear between samples, NaN between
    samples one of which has no truth): what the import should give at its rows. Taxel lines
    and joint states leave 3 and 7 ms after their sample, a latency the bag cannot show: a row
    at time t holds the sample of t - 3 ms (taxels) and t - 7 ms (truth)."""
    x = (s.t_ns - s.t_ns[0]) / 1e9

    def at(values: np.ndarray, latency_ns: int) -> np.ndarray:
        y = (t_ns - latency_ns - s.t_ns[0]) / 1e9
        v = values.reshape(len(x), -1)
        return np.stack([np.interp(y, x, v[:, i]) for i in range(v.shape[1])], axis=1)

    return at(s.g, 0), at(s.c, lib.TAXEL_OFFSET_NS), at(s.q, lib.TRUTH_OFFSET_NS)


def _check_import(path: Path, s: lib.Session, tmp_path: Path) -> None:
    out = tmp_path / "imported"
    r = CliRunner().invoke(
        app, ["import", str(path), "--out", str(out), "--joint-state-topic", "/joint_states"]
    )
    assert r.exit_code == 0, r.output
    assert CliRunner().invoke(app, ["validate", str(out)]).exit_code == 0
    ds = load_dataset(out)
    f = ds.frame
    # two simulated grasps -> two grasps, split where the hand came back open
    assert ds.grasp_ids == ["bag-000", "bag-001"]
    prov = ds.metadata.provenance
    row_ns = np.concatenate(
        [prov["grasp_start_ns"][gid] + np.round(part["t"].to_numpy() * 1e9).astype(np.int64)
         for gid, part in f.groupby("grasp", sort=False)]
    )
    g_ref, c_ref, q_ref = _reference_at(s, row_ns)
    # compare over the simulated grasps' rows (not the reopening between them)
    in_grasp = np.zeros(len(row_ns), bool)
    for a, b in s.grasp_rows:
        in_grasp |= (row_ns >= s.t_ns[a]) & (row_ns <= s.t_ns[b - 1])
    assert in_grasp.sum() > 0.9 * sum(b - a for a, b in s.grasp_rows)
    g = f[HAND.g_columns].to_numpy()[in_grasp]
    c = f[HAND.c_columns].to_numpy()[in_grasp]
    q = f[HAND.q_columns].to_numpy()[in_grasp]
    g_ok = np.all(np.abs(g - g_ref[in_grasp]) <= G_TOL, axis=1)
    c_ok = np.all(np.abs(c - c_ref[in_grasp]) <= C_TOL, axis=1)
    has_q = np.isfinite(q_ref[in_grasp]).all(axis=1)
    q_ok = np.all(np.abs(q - q_ref[in_grasp]) <= Q_TOL, axis=1)[has_q]
    assert has_q.mean() > 0.9
    assert g_ok.mean() >= 0.95, g_ok.mean()
    assert c_ok.mean() >= 0.95, c_ok.mean()
    assert q_ok.mean() >= 0.95, q_ok.mean()
    assert (f[SCISSOR_COLUMN] == lib.SCISSOR_COUNTS).all()
    assert np.allclose(np.diff(f["t"].to_numpy())[np.diff(f["t"].to_numpy()) > 0], 0.02)


def test_a_ros2_mcap_bag_imports_back_to_the_simulated_grasps(session, tmp_path) -> None:
    bag = lib.write_ros2_bag(session, tmp_path / "session_ros2", storage="mcap")
    assert list(bag.glob("*.mcap"))
    _check_import(bag, session, tmp_path)


def test_a_ros1_bag_imports_back_to_the_simulated_grasps(session, tmp_path) -> None:
    bag = lib.write_ros1_bag(session, tmp_path / "session.bag")
    _check_import(bag, session, tmp_path)


def test_a_ros2_sqlite3_bag_and_a_bare_mcap_file_import_too(session, tmp_path) -> None:
    bag = lib.write_ros2_bag(session, tmp_path / "sqlite", storage="sqlite3")
    a, _ = import_bag(bag, BagImportConfig(joint_state_topic="/joint_states"))
    mcap_bag = lib.write_ros2_bag(session, tmp_path / "mc", storage="mcap")
    bare = next(mcap_bag.glob("*.mcap"))  # the storage file alone, without metadata.yaml
    b, _ = import_bag(bare, BagImportConfig(joint_state_topic="/joint_states"))
    cols = [*HAND.g_columns, *HAND.c_columns, *HAND.q_columns]
    np.testing.assert_allclose(a[cols].to_numpy(), b[cols].to_numpy(), equal_nan=True)


def test_taxels_are_zeroed_at_each_grasp_start_like_the_live_reader(session, tmp_path) -> None:
    bag = lib.write_ros2_bag(session, tmp_path / "b", storage="mcap")
    frame, meta = import_bag(bag)
    # the unloaded levels differ per taxel; after zeroing an untouched taxel reads 0
    first = frame.groupby("grasp").head(1)[HAND.c_columns].to_numpy()
    assert np.abs(first).max() < 0.01
    assert meta.provenance["taxel_type"] == "std_msgs/msg/UInt16MultiArray"
    assert frame[HAND.q_columns].isna().all().all()  # no --joint-state-topic: no truth


def _bad(tmp_path: Path, session: lib.Session) -> Path:
    return lib.write_ros2_bag(session, tmp_path / "bad", storage="mcap")


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--status-topic", "/nope"], ["no topic /nope", "gripper status"]),
        (["--taxel-topic", "/joint_states"], ["topic /joint_states has type", "taxels"]),
        (["--joint-state-topic", "/taxels"], ["topic /taxels has type", "JointState"]),
    ],
)
def test_a_bad_topic_is_one_line_naming_bag_and_topic(session, tmp_path, args, expect) -> None:
    bag = _bad(tmp_path, session)
    r = CliRunner().invoke(app, ["import", str(bag), "--out", str(tmp_path / "o"), *args])
    assert r.exit_code == 2
    line = " ".join(r.output.split())
    assert str(bag) in line and all(e in line for e in expect), r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "o").exists()


def test_a_corrupt_or_empty_bag_is_one_line(tmp_path) -> None:
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    r = CliRunner().invoke(app, ["import", str(junk), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "not a readable ROS bag" in r.output and "Traceback" not in r.output

    from rosbags.rosbag2 import StoragePlugin, Writer

    from gripstate.ros.messages import ROBOTIQ_INPUT, typestore

    empty = tmp_path / "empty"
    with Writer(empty, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/Robotiq3FGripperRobotInput", ROBOTIQ_INPUT, typestore=typestore())
    with pytest.raises(BagError, match="topic /Robotiq3FGripperRobotInput holds no messages"):
        import_bag(empty)


def test_a_clock_jump_in_the_bag_is_a_gap_not_a_grid_of_billions_of_rows(session, tmp_path):
    # each topic's last message again ten years later: the rows in between have no data and
    # were built anyway (117 GiB); now rows exist only where the messages are
    ten_years_ns = 10 * 365 * 86400 * 10**9
    plain = lib.write_ros2_bag(session, tmp_path / "plain")
    jumped = lib.write_ros2_bag(session, tmp_path / "jumped", late_copy_ns=ten_years_ns)
    a, _ = import_bag(plain, BagImportConfig())
    b, meta = import_bag(jumped, BagImportConfig())
    assert len(a) <= len(b) <= len(a) + 1  # the late pair may make one row of its own
    cols = [c for c in a.columns if c not in ("grasp", "object")]
    assert np.array_equal(
        a[cols].to_numpy(float), b[cols].head(len(a)).to_numpy(float), equal_nan=True
    )
    assert meta.provenance["rows_dropped"] > 10**9  # the gap is counted, not materialised


@pytest.mark.parametrize("rate_hz", [30.0, 50.0, 60.0, 100.0])
def test_row_indices_hold_every_row_the_full_grid_gives_a_value(rate_hz) -> None:
    from gripstate.dataset.align import align_to_rows
    from gripstate.ros.bags import row_indices

    rng = np.random.default_rng(int(rate_hz))
    period_ns = 1e9 / rate_hz
    max_gap_ns = 0.1e9
    for _ in range(20):
        # messages on the row grid, off it, and with gaps longer than max_gap
        k = np.sort(rng.choice(400, size=120, replace=False))
        t = np.round(k * period_ns).astype(np.int64) + rng.choice([0, 0, 3_000_000], size=120)
        t = np.unique(t)
        grid = np.round(np.arange(int((t[-1] - t[0]) / period_ns) + 1) * period_ns)
        full = np.isfinite(
            align_to_rows((t - t[0]) / 1e9, np.ones((len(t), 1)), grid / 1e9, max_gap_ns / 1e9)
        )[:, 0]
        built = row_indices(t, period_ns, max_gap_ns)
        assert set(np.flatnonzero(full)) <= set(built.tolist())  # no row with data is lost
        assert len(built) <= len(grid)
