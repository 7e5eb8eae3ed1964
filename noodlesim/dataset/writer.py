"""Writing a dataset's shards: :class:`~noodlesim.sample.SampleRow` s to Parquet, with their sidecars.

Shard ``i`` (``data/shard-{i:06d}.parquet``, zstd) is complete iff it exists: it is written to a
temporary file, its sidecar ``meta/shards/shard-{i:06d}.json`` (sha256, row count, first sample, and
what the caller adds) is written atomically, then the Parquet file is renamed into place
(:func:`noodlesim.io.write_with_sidecar`). Generation and :mod:`learn.synthetic` both write here.
"""

from __future__ import annotations

from collections.abc import Sequence

from noodlesim import io
from noodlesim.dataset import schema
from noodlesim.sample import SampleRow

import pyarrow as pa
import pyarrow.parquet as pq


def shard_table(rows: Sequence[SampleRow]) -> pa.Table:
    """The rows as an Arrow table of the current schema (:data:`schema.ARROW_SCHEMA`)."""
    return pa.Table.from_pylist([r.to_arrow() for r in rows], schema=schema.ARROW_SCHEMA)


def write_shard(lay: schema.Layout, shard: int, rows: Sequence[SampleRow], extra: dict | None = None) -> dict:
    """Writes shard ``shard`` of the dataset at ``lay`` and its sidecar; returns the sidecar."""
    table = shard_table(rows)
    final = lay.shard(shard)
    fields = {
        "shard_index": shard,
        "file": final.name,
        "rows": table.num_rows,
        "first_sample": rows[0].sample_index if rows else None,
        **(extra or {}),
    }
    return io.write_with_sidecar(
        final, lambda tmp: pq.write_table(table, tmp, compression="zstd"), lay.shard_sidecar(shard), fields
    )
