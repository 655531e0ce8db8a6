"""The Parquet store of a certificate run: one file per chunk of per-robot rows, and the
manifest of the run they belong to, so that a stopped run resumes where it stopped."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ev3drive.encoding import dumps, jsonable
from ev3drive.errors import ParameterError

__all__ = ["ChunkStore", "concat_rows"]


def concat_rows(tables: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The per-robot rows of ``tables`` (chunks with the same columns), one after another."""
    if not tables:
        return {}
    return {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}


class ChunkStore:
    """A folder of per-chunk Parquet files and the manifest of the run they belong to.

    ``manifest.json`` holds what was certified (design, population, seed, N, chunk size); a
    store written for another run is refused rather than mixed. Each chunk is written to a
    temporary name and renamed, so a killed run leaves only whole chunks.

    Parameters
    ----------
    path : str or Path
        The folder (created on first write).
    manifest : dict
        The run's description; must match the stored one when the folder already has one.
    """

    def __init__(self, path: str | Path, manifest: dict[str, Any]) -> None:
        self.path = Path(path)
        self.manifest = jsonable(manifest)
        mf = self.path / "manifest.json"
        if mf.exists():
            import json

            try:
                old = json.loads(mf.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise ParameterError("--store", str(self.path), f"unreadable manifest ({exc})"
                                     ) from None
            if old != json.loads(dumps(self.manifest)):
                diff = sorted(k for k in set(old) | set(self.manifest)
                              if old.get(k) != json.loads(dumps(self.manifest)).get(k))
                # the robots do not depend on the chunk size, but the stored chunks are by index
                hint = (f"; its chunks are stored by index: resume with --chunk-size "
                        f"{old['chunk_size']} (the certificate is the same for any chunk size)"
                        if diff == ["chunk_size"] else "")
                raise ParameterError("--store", str(self.path), "holds chunks of another run "
                                     f"(differs in {diff}); use an empty folder{hint}")

    def _chunk_path(self, index: int) -> Path:
        return self.path / f"chunk-{index:06d}.parquet"

    def done(self) -> set[int]:
        """Indices of the chunks already stored."""
        if not self.path.is_dir():
            return set()
        return {int(p.stem.split("-")[1]) for p in self.path.glob("chunk-*.parquet")}

    def write(self, index: int, table: dict[str, np.ndarray]) -> None:
        """Store chunk ``index`` (atomically: temporary file, then rename)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.path.mkdir(parents=True, exist_ok=True)
        mf = self.path / "manifest.json"
        if not mf.exists():
            mf.write_text(dumps(self.manifest), encoding="utf-8")
        final = self._chunk_path(index)
        tmp = final.with_suffix(".tmp")
        pq.write_table(pa.table(table), tmp)
        os.replace(tmp, final)

    def read(self, indices: Sequence[int]) -> dict[str, np.ndarray]:
        """Chunks ``indices``, concatenated in that order."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = []
        for i in indices:
            path = self._chunk_path(i)
            try:
                t = pq.read_table(path)
                tables.append({k: t.column(k).to_numpy() for k in t.column_names})
            except (pa.ArrowException, OSError) as exc:
                # a chunk cut short (a full disk) or edited: name it, so that it can be removed
                # and computed again, rather than end in the reader's own error
                raise ParameterError("--store", str(path), "is not a chunk this store can "
                                     f"read ({' '.join(str(exc).split())[:120]}); delete "
                                     "it and rerun to compute it again") from None
        if tables and any(set(t) != set(tables[0]) for t in tables):
            raise ParameterError("--store", str(self.path), "holds chunks with different "
                                 "columns; use an empty folder")
        return concat_rows(tables)
