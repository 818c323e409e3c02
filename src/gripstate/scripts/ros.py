"""``gripstate import BAG --out DATASET``: ROS 1 / ROS 2 bags into the dataset format.

The conversion lives in :mod:`gripstate.ros.bags`; see docs/ros.md.
"""

from __future__ import annotations

from pathlib import Path

import typer

from gripstate.scripts._common import console, positive_float, user_errors


def import_cmd(
    bag: Path = typer.Argument(
        ..., help="A ROS 1 .bag file, a ROS 2 bag folder, or a .db3 / .mcap storage file."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Dataset to write (folder, .parquet, .csv)."),
    status_topic: str = typer.Option(
        "/Robotiq3FGripperRobotInput", help="Robotiq3FGripperRobotInput topic (gPOA/B/C, gPOS)."
    ),
    taxel_topic: str = typer.Option(
        "/taxels",
        help="UInt16MultiArray (raw ADC) or Float32MultiArray ([0, 1]) topic, 9 values in c_* "
        "order; 'none': no taxels (contacts 0).",
    ),
    joint_state_topic: str | None = typer.Option(
        None, help="sensor_msgs/JointState ground truth in URDF conventions (default: none)."
    ),
    joint_prefix: str = typer.Option("", help="URDF joint prefix of those joint states."),
    rate: float = typer.Option(50.0, callback=positive_float, help="Row rate, Hz."),
    max_gap: float = typer.Option(
        0.1,
        callback=positive_float,
        help="Longest interval between status/taxel messages interpolated, s.",
    ),
    truth_max_gap: float = typer.Option(
        0.1, callback=positive_float, help="Longest interval between joint states interpolated, s."
    ),
    segment: bool = typer.Option(
        True, "--segment/--no-segment", help="Split grasps where the hand is back open (as live)."
    ),
    open_margin: float = typer.Option(
        10.0, help="Fully open = every g <= motor_open + this many counts."
    ),
    object_name: str = typer.Option("unknown", "--object", help="The object column."),
    grasp_prefix: str = typer.Option("bag", help="Grasp ids are PREFIX-000, PREFIX-001, ..."),
    overwrite: bool = typer.Option(False, help="Replace an existing dataset at --out."),
) -> None:
    """Import a ROS bag (gripper status, taxels, optional joint states) as a dataset."""
    from gripstate.dataset.io import write_dataset
    from gripstate.ros.bags import BagImportConfig, import_bag

    with user_errors():
        if out.exists() and not overwrite:
            raise ValueError(f"{out}: already exists (pass --overwrite)")
        config = BagImportConfig(
            status_topic=status_topic,
            taxel_topic=None if taxel_topic.lower() == "none" else taxel_topic,
            joint_state_topic=joint_state_topic,
            joint_prefix=joint_prefix,
            rate_hz=rate,
            max_gap_s=max_gap,
            truth_max_gap_s=truth_max_gap,
            open_margin_counts=open_margin,
            segment_grasps=segment,
            object_name=object_name,
            grasp_prefix=grasp_prefix,
        )
        frame, meta = import_bag(bag, config)
        path = write_dataset(frame, out, meta, overwrite=overwrite)
    n_grasps = frame["grasp"].nunique()
    dropped = meta.provenance["rows_dropped"]
    if joint_state_topic is not None and not frame[meta.hand.q_columns].notna().any().any():
        console.print(  # the data is written; its ground truth is missing, and should be said
            f"warning: no joint state on {joint_state_topic} lies within the status messages' "
            "time span: every q_* is NaN (are the joint states stamped on another clock, e.g. "
            "sim time? the import uses their header stamps)",
            highlight=False,
        )
    console.print(
        f"[green]{path}[/]: {len(frame)} rows at {rate:g} Hz, {n_grasps} grasp(s) from {bag}"
        + (f" ({dropped} rows without motor or contact data dropped)" if dropped else ""),
        highlight=False,
    )


def register(app: typer.Typer) -> None:
    app.command("import")(import_cmd)
