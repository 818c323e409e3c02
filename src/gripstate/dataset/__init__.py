"""Datasets: the table contract, Parquet/CSV I/O with metadata, validation, sequences and splits."""

from gripstate.dataset.io import Dataset, load_dataset, read_metadata, write_dataset
from gripstate.dataset.schema import FORMAT_VERSION, DatasetError, DatasetMetadata
from gripstate.dataset.sequences import GraspSequence, SequenceBatch, split_grasps

__all__ = [
    "Dataset",
    "DatasetError",
    "DatasetMetadata",
    "FORMAT_VERSION",
    "GraspSequence",
    "SequenceBatch",
    "load_dataset",
    "read_metadata",
    "split_grasps",
    "write_dataset",
]
