"""Several ``gripstate simulate`` folders joined into one pretraining corpus.

``benchmarks/pretrain.py`` trains on the join and the shipped ``split.json`` names grasps by
their joined ids, so every script that reads the corpus back (``uncertainty.py``,
``bench_length_batches.py``) joins it the same way here. Importable as ``_corpus`` from the
scripts beside it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd

from gripstate.dataset import load_dataset
from gripstate.dataset.io import Dataset
from gripstate.dataset.schema import GRASP


def machine_free(argv: list[str]) -> list[str]:
    """A command line for a file that ships in the package: every absolute path becomes its
    last component (a data folder's name; the fingerprints recorded beside it identify the
    data), so nothing in the wheel names the machine it was built on."""
    return [Path(a).name if a.startswith("/") else a for a in argv]


def join_corpora(folders: list[Path]) -> tuple[Dataset, list[Dataset]]:
    """The folders' grasps as one dataset, and each folder's own dataset.

    Two simulate runs name their grasps alike (``OBJECT-N``): when any id occurs in more
    than one folder, every grasp id is prefixed with its folder's name (``wide_close-mug-3``),
    which must then differ. One folder is returned as it is. The joined metadata is the first
    folder's, with the provenance replaced by ``{"generator": "benchmarks/_corpus.py",
    "parts": [folder names]}`` (callers that ship a corpus record the parts in full).
    """
    parts = [load_dataset(f) for f in folders]
    if len(parts) == 1:
        return parts[0], parts
    frames = [d.frame for d in parts]
    if _prefixed(folders, parts):
        frames = [
            fr.assign(**{GRASP: f.name + "-" + fr[GRASP].astype(str)})
            for fr, f in zip(frames, folders, strict=True)
        ]
    meta = dataclasses.replace(
        parts[0].metadata,
        provenance={"generator": "benchmarks/_corpus.py", "parts": [f.name for f in folders]},
    )
    joined = Dataset(pd.concat(frames, ignore_index=True), meta, "+".join(map(str, folders)))
    return joined, parts


def _prefixed(folders: list[Path], parts: list[Dataset]) -> bool:
    """Whether :func:`join_corpora` prefixes the ids: when any id occurs in more than one
    folder (then the folder names must differ)."""
    ids = [g for d in parts for g in d.grasp_ids]
    if len(parts) == 1 or len(set(ids)) == len(ids):
        return False
    names = [f.name for f in folders]
    if len(set(names)) != len(names):
        raise SystemExit("corpus folders share grasp ids and folder names; cannot join")
    return True


def joined_ids(folders: list[Path], parts: list[Dataset]) -> list[list[str]]:
    """Each folder's grasp ids as :func:`join_corpora` names them in the join."""
    if not _prefixed(folders, parts):
        return [list(d.grasp_ids) for d in parts]
    return [[f"{f.name}-{g}" for g in d.grasp_ids] for f, d in zip(folders, parts, strict=True)]
