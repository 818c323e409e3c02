"""Reading and writing datasets: Parquet (file or folder) with JSON metadata, or CSV.

On disk a dataset is one of:

* a folder holding ``metadata.json`` and one or more ``*.parquet`` files (any depth, read in
  sorted path order) -- what gripstate writes;
* a single ``NAME.parquet`` file; its metadata sits beside it in ``NAME.meta.json`` and is also
  embedded in the Parquet schema under the key ``gripstate``;
* a ``NAME.csv`` file with the same columns; metadata optional (``NAME.meta.json``), else the
  hand given by the caller (default: the Robotiq 3F).

Writes are atomic: everything goes to a temporary sibling first and is renamed into place, so a
failed write never leaves a half-written dataset or destroys the previous one.

``overwrite`` replaces only what the same command wrote (:func:`check_replaceable`): a gripstate
dataset whose metadata names the same ``provenance.generator`` and that holds nothing but the
files a dataset write makes. Anything else at the path (a user's folder, another command's
output, a stray file inside a dataset folder) is refused with one message, and nothing is
deleted.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from gripstate.dataset.schema import (
    GRASP,
    OBJECT,
    TIME,
    DatasetError,
    DatasetMetadata,
)
from gripstate.dataset.sequences import GraspSequence, SequenceBatch, sequences_from_frame
from gripstate.dataset.validate import Issue, validate_frame
from gripstate.hand import Hand
from gripstate.provenance import json_default

__all__ = [
    "Dataset",
    "load_dataset",
    "write_dataset",
    "read_metadata",
    "atomic_output",
    "atomic_write_text",
    "check_replaceable",
    "METADATA_FILE",
    "PARQUET_METADATA_KEY",
]

METADATA_FILE = "metadata.json"
PARQUET_METADATA_KEY = b"gripstate"


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    Whatever is written to the temporary path replaces ``path`` at once, with the usual file
    permissions; on an exception it is deleted and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename."""
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _umask() -> int:
    """The process's umask. Linux shows it in /proc; elsewhere it is read by setting it, which
    for an instant gives a file another thread creates no mask at all."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name.rsplit(".", 1)[0] + ".meta.json")


def _writes_file(path: Path) -> bool:
    return path.suffix in (".parquet", ".csv")


def check_replaceable(path: str | os.PathLike[str], generator: str | None) -> None:
    """Raise :class:`DatasetError` unless ``path`` is free or holds what ``generator`` wrote.

    What ``--overwrite`` may replace: a dataset folder holding only ``metadata.json`` and
    ``data/*.parquet``, or a ``.parquet`` / ``.csv`` file with its ``.meta.json``, whose
    metadata's ``provenance.generator`` equals ``generator``. The check reads, never deletes.

    Args:
        path: the output path (folder, ``.parquet`` or ``.csv``).
        generator: ``provenance["generator"]`` of the dataset about to be written.
    """
    path = Path(path)
    targets = [path, _sidecar(path)] if _writes_file(path) else [path]
    if not any(t.exists() or t.is_symlink() for t in targets):
        return

    def refuse(why: str) -> DatasetError:
        return DatasetError(
            f"{path}: {why}; refusing to replace it (nothing was changed: choose another output "
            "path, or move it away yourself)"
        )

    if path.is_symlink():
        raise refuse("exists and is a symbolic link")
    if path.exists() and _writes_file(path) != path.is_file():
        kind = "a folder" if path.is_dir() else "not a folder"
        raise refuse(
            f"exists and is {kind}, not a dataset {'file' if _writes_file(path) else 'folder'}"
        )
    try:
        meta = read_metadata(path) if path.exists() else read_metadata_file(_sidecar(path))
    except DatasetError:
        meta = None
    if meta is None:
        raise refuse("exists and is not a gripstate dataset (no readable metadata)")
    old = meta.provenance.get("generator")
    if old != generator:
        raise refuse(f"exists and was written by {old!r}, not by {generator!r}")
    if path.is_dir():
        for p in sorted(path.rglob("*")):
            rel = p.relative_to(path)
            ours = (
                rel == Path(METADATA_FILE)
                or (rel == Path("data") and p.is_dir())
                or (rel.parent == Path("data") and rel.suffix == ".parquet" and p.is_file())
            )
            if not ours:
                raise refuse(f"holds {rel.as_posix()!r}, which no dataset write made")


@dataclass
class Dataset:
    """A dataset in memory: the table, its metadata and where it came from.

    Attributes:
        frame: all rows, grasps contiguous, original extra columns kept.
        metadata: format version, hand, rates, provenance.
        source: path it was read from (for messages).
    """

    frame: pd.DataFrame
    metadata: DatasetMetadata
    source: str = "<memory>"

    @property
    def hand(self) -> Hand:
        return self.metadata.hand

    @property
    def grasp_ids(self) -> list[str]:
        """Grasp ids in order of first appearance."""
        return list(pd.unique(self.frame[GRASP].astype(str)))

    def grasp_objects(self) -> dict[str, str]:
        """grasp id -> object name."""
        first = self.frame.drop_duplicates(GRASP)
        return dict(zip(first[GRASP].astype(str), first[OBJECT].astype(str), strict=True))

    def sequences(self) -> list[GraspSequence]:
        """One :class:`GraspSequence` per grasp, in order of first appearance."""
        return sequences_from_frame(self.frame, self.hand)

    def batch(self, grasps: list[str] | None = None) -> SequenceBatch:
        """Padded arrays of the given grasps (default all), see :class:`SequenceBatch`."""
        seqs = self.sequences()
        if grasps is not None:
            by_id = {s.grasp: s for s in seqs}
            unknown = [g for g in grasps if g not in by_id]
            if unknown:
                raise DatasetError(f"{self.source}: unknown grasp ids {unknown[:5]}")
            seqs = [by_id[g] for g in grasps]
        return SequenceBatch.from_sequences(seqs, self.hand.finger_names)

    def subset(self, grasps: list[str]) -> Dataset:
        keep = set(grasps)
        frame = self.frame[self.frame[GRASP].astype(str).isin(keep)].reset_index(drop=True)
        return Dataset(frame, self.metadata, self.source)


def _data_files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(path.rglob("*.parquet")) or sorted(path.rglob("*.csv"))
    return [path]


def read_metadata(path: str | os.PathLike[str]) -> DatasetMetadata | None:
    """Metadata of a dataset at ``path`` (folder, Parquet or CSV), or None if it has none."""
    path = Path(path)
    c = path / METADATA_FILE if path.is_dir() else _sidecar(path)
    if c.exists():
        return read_metadata_file(c)
    if path.is_file() and path.suffix == ".parquet":
        try:
            meta = pq.read_schema(path).metadata or {}
        except (pa.ArrowInvalid, OSError) as e:
            raise DatasetError(f"{path}: not a readable Parquet file ({e})") from None
        if PARQUET_METADATA_KEY in meta:
            return DatasetMetadata.from_dict(
                json.loads(meta[PARQUET_METADATA_KEY]), source=f"{path} (embedded metadata)"
            )
    return None


def read_metadata_file(path: str | os.PathLike[str]) -> DatasetMetadata:
    """Parse one metadata JSON file (``metadata.json`` or ``NAME.meta.json``)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except (UnicodeDecodeError, OSError) as e:
        raise DatasetError(f"{path}: cannot read the metadata ({e})") from None
    return DatasetMetadata.from_dict(d, source=str(path))


def _read_table(path: Path) -> pd.DataFrame:
    try:
        if path.suffix == ".parquet":
            return pd.read_parquet(path)
        if path.suffix == ".csv":
            return pd.read_csv(path, dtype={GRASP: str, OBJECT: str})
    except pd.errors.EmptyDataError:
        return pd.DataFrame()
    except (pa.ArrowInvalid, OSError, ValueError, pd.errors.ParserError) as e:
        raise DatasetError(f"{path}: cannot read the table ({e})") from None
    raise DatasetError(f"{path}: unknown file type {path.suffix!r}; expected .parquet or .csv")


def _check_metadata_hand(meta: DatasetMetadata, hand: Hand | None, source: str) -> list[Issue]:
    if hand is None:
        return []
    unknown = [f for f in meta.hand.finger_names if f not in hand.finger_names]
    if unknown:
        return [
            Issue(
                source,
                f"metadata names unknown fingers {unknown}; hand {hand.name!r} has "
                f"{list(hand.finger_names)}",
            )
        ]
    return []


def _raise(issues: list[Issue], source: str) -> None:
    """One line: how many problems and the first; ``DatasetError.issues`` holds them all."""
    if len(issues) == 1:  # the issue names its file; the source only where it is another
        first = str(issues[0])
        raise DatasetError(first if first.startswith(str(source)) else f"{source}: {first}", issues)
    raise DatasetError(
        f"{source}: {len(issues)} problems with the dataset, the first: {issues[0]} "
        "(gripstate validate lists them all)",
        issues,
    )


def iter_issues(path: str | os.PathLike[str], hand: Hand | None = None) -> Iterator[Issue]:
    """Every violation of the contract in the dataset at ``path`` (nothing raised for data)."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or folder")
    meta = read_metadata(path)
    yield from _check_metadata_hand(meta, hand, str(path)) if meta else ()
    h = meta.hand if meta else (hand or DatasetMetadata().hand)
    files = _data_files(path)
    if not files:
        yield Issue(str(path), "the folder holds no .parquet or .csv files")
        return
    seen: dict[str, str] = {}
    for f in files:
        frame = _read_table(f)
        yield from validate_frame(frame, h, str(f))
        if GRASP in frame:
            yield from _grasps_in_two_files(frame, str(f), seen)


def _grasps_in_two_files(frame: pd.DataFrame, file: str, seen: dict[str, str]) -> list[Issue]:
    """Issues for grasps of ``frame`` already seen in another file; records this file's."""
    out = []
    for g in pd.unique(frame[GRASP].astype(str)):
        if g in seen and seen[g] != file:
            out.append(
                Issue(
                    file, f"grasp also appears in {seen[g]} (one grasp, one file)", GRASP, grasp=g
                )
            )
        else:
            seen[g] = file
    return out


def load_dataset(
    path: str | os.PathLike[str],
    hand: Hand | None = None,
    validate: bool = True,
    require_truth: bool = True,
) -> Dataset:
    """Read a dataset (folder, Parquet or CSV) and check it against the contract.

    A grasp whose rows are spread over two files is an error (its rows would be merged into
    one sequence out of time order), with or without ``validate``.

    Args:
        path: dataset folder, ``.parquet`` or ``.csv`` file.
        hand: expected hand; used for CSV without metadata and checked against metadata.
        validate: check every row (raises :class:`DatasetError` listing all violations).
        require_truth: the ``q_*`` columns must be present; False (data to predict on) adds
            absent ones as NaN (not observed).
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or folder")
    meta = read_metadata(path)
    no_metadata = meta is None
    if meta is None:
        meta = DatasetMetadata(hand=hand) if hand is not None else DatasetMetadata()
        meta.provenance = {
            "note": f"no metadata found beside {path}; defaults assumed, sample rate measured"
        }
    issues = _check_metadata_hand(meta, hand, str(path))
    frames = []
    files = _data_files(path)
    if not files:
        _raise([Issue(str(path), "the folder holds no .parquet or .csv files")], str(path))
    seen: dict[str, str] = {}
    for f in files:
        frame = _read_table(f)
        if validate:
            issues += validate_frame(frame, meta.hand, str(f), with_truth=require_truth)
        if GRASP in frame and len(files) > 1:
            issues += _grasps_in_two_files(frame, str(f), seen)
        frames.append(frame)
    if issues:
        _raise(issues, str(path))
    frame = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    for c in meta.hand.q_columns:
        if c not in frame:
            frame[c] = np.nan  # only without require_truth: not observed
    frame[GRASP] = frame[GRASP].astype(str)
    frame[OBJECT] = frame[OBJECT].astype(str)
    ds = Dataset(frame, meta, str(path))
    if no_metadata:  # the rows' own rate, not an assumed one
        from gripstate.dataset.summary import measured_rate_hz

        rate = measured_rate_hz(ds)
        meta.sensor_rate_hz = round(rate, 3) if rate is not None else meta.sensor_rate_hz
    return ds


def _normalise_for_write(frame: pd.DataFrame, hand: Hand) -> pd.DataFrame:
    out = frame.copy()
    out[GRASP] = out[GRASP].astype(str)
    out[OBJECT] = out[OBJECT].astype(str)
    for c in [TIME, *hand.g_columns, *hand.c_columns, *hand.q_columns]:
        if c in out:
            out[c] = out[c].astype(np.float64)
    return out


def write_dataset(
    frame: pd.DataFrame,
    path: str | os.PathLike[str],
    metadata: DatasetMetadata,
    overwrite: bool = False,
    validate: bool = True,
) -> Path:
    """Write a dataset atomically.

    ``path`` ending in ``.parquet`` or ``.csv`` writes one file (plus ``.meta.json``);
    anything else writes a folder with ``metadata.json`` and ``data/part-00000.parquet``.

    Args:
        frame: the table (see :mod:`gripstate.dataset.schema`).
        path: destination.
        metadata: written beside the data (and inside Parquet files).
        overwrite: replace an existing dataset at ``path`` written by the same generator
            (``metadata.provenance["generator"]``); anything else there is refused
            (:func:`check_replaceable`).
        validate: refuse to write a table that violates the contract.
    Returns:
        the path written.
    """
    path = Path(path)
    if _writes_file(path):
        # X.parquet and X.csv share X.meta.json: writing one beside the other would give the
        # other this dataset's metadata (its rate, units and provenance)
        twins = [path.with_suffix(x) for x in (".parquet", ".csv") if x != path.suffix]
        twin = next((t for t in twins if t.exists()), None)
        if twin is not None:
            raise DatasetError(
                f"{path}: {twin.name} is beside it, and both would share the metadata file "
                f"{_sidecar(path).name}; refusing to write (nothing was changed: choose "
                "another name)"
            )
        if not path.exists() and _sidecar(path).exists() and not overwrite:
            raise DatasetError(
                f"{_sidecar(path)}: already exists (the metadata file {path.name} is written "
                "with; pass --overwrite to replace it)"
            )
    if path.exists() and not overwrite:
        raise DatasetError(f"{path}: already exists (pass overwrite=True / --overwrite)")
    check_replaceable(path, metadata.provenance.get("generator"))
    if validate:
        issues = validate_frame(frame, metadata.hand, str(path))
        if issues:
            _raise(issues, f"refusing to write {path}")
    frame = _normalise_for_write(frame, metadata.hand)
    meta_json = json.dumps(metadata.to_dict(), indent=2, default=json_default)
    path.parent.mkdir(parents=True, exist_ok=True)

    if path.suffix in (".parquet", ".csv"):
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            if path.suffix == ".parquet":
                _write_parquet(frame, tmp, meta_json)
            else:
                frame.to_csv(tmp, index=False)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        atomic_write_text(_sidecar(path), meta_json)
        return path

    tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        os.chmod(tmpdir, 0o777 & ~_umask())  # mkdtemp makes 0700; a dataset is a plain folder
        (tmpdir / "data").mkdir()
        _write_parquet(frame, tmpdir / "data" / "part-00000.parquet", meta_json)
        (tmpdir / METADATA_FILE).write_text(meta_json, encoding="utf-8")
        if path.exists():  # checked above: a dataset folder of the same generator
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / "dataset")
            os.replace(tmpdir, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmpdir, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return path


def _write_parquet(frame: pd.DataFrame, path: Path, meta_json: str) -> None:
    table = pa.Table.from_pandas(frame, preserve_index=False)
    schema_meta = dict(table.schema.metadata or {})
    schema_meta[PARQUET_METADATA_KEY] = meta_json.encode()
    pq.write_table(table.replace_schema_metadata(schema_meta), path, compression="zstd")
