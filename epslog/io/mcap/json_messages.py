"""JSON messages, parsed in bulk by pyarrow's JSON reader into one struct per message."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...errors import DataError
from .fields import tokens


def _json_schema_for(paths: Sequence[str]):
    """An Arrow schema with just the fields ``paths`` name (numbers as float64)."""
    import pyarrow as pa

    tree: dict = {}
    for path in paths:
        node = tree
        toks = tokens(path)
        for k, tok in enumerate(toks):
            key = ("[]",) if isinstance(tok, int) else tok
            if k == len(toks) - 1:
                if node.get(key) is not None:
                    return None  # a field both a number and a container: let the parser infer
                node[key] = None
            else:
                child = node.get(key, {})
                if child is None:
                    return None
                node[key] = child
                node = child
    def build(node):
        if node is None:
            return pa.float64()
        if ("[]",) in node:
            if len(node) > 1:
                raise ValueError
            return pa.list_(build(node[("[]",)]))
        return pa.struct([pa.field(k, build(v)) for k, v in node.items()])

    try:
        typ = build(tree)
    except ValueError:
        return None
    return pa.schema(list(typ)) if pa.types.is_struct(typ) else None


def parse_json(path: Path, topic: str, blobs: list, fields: Sequence[str] | None = None) -> object:
    """JSON messages (binary arrays, one message each) into one struct per message.

    With ``fields`` (field paths), only those are parsed into columns (the
    others are skipped, which is faster); a field missing from every message
    then makes the parser infer the whole schema, so that the error about it
    can list the fields there are.
    """
    import pyarrow as pa
    import pyarrow.json as pj

    pieces = []
    biggest = 1
    count = 0
    for arr in blobs:
        if len(arr) == 0:
            continue
        offs = np.frombuffer(arr.buffers()[1], dtype=np.int32, count=len(arr) + 1, offset=4 * arr.offset)
        lengths = np.diff(offs)
        if np.any(lengths == 0):
            i = count + int(np.flatnonzero(lengths == 0)[0])
            raise DataError(f"{path}: topic '{topic}', message {i + 1}: empty message, not JSON")
        start, stop = int(offs[0]), int(offs[-1])
        body = np.frombuffer(arr.buffers()[2], dtype=np.uint8, count=stop - start, offset=start)
        if body.size and (body.max() >= 0x0A) and (np.count_nonzero(body == 10) or np.count_nonzero(body == 13)):
            # JSON allows white space anywhere outside strings, and newlines only there
            body = body.copy()
            body[(body == 10) | (body == 13)] = 32
        pieces.append(body)
        pieces.append(np.frombuffer(b"\n", dtype=np.uint8))
        biggest = max(biggest, body.size + 1)
        count += len(arr)
    if not count:
        return pa.chunked_array([], type=pa.struct([]))
    buf = pa.py_buffer(np.concatenate(pieces))
    # Each piece is the messages of one chunk back to back ("{..}{..}"): pyarrow's
    # parser reads consecutive values in a block, blocks end at newlines.
    options = pj.ReadOptions(block_size=max(biggest, 1 << 20))
    schema = _json_schema_for(fields) if fields else None
    table = None
    if schema is not None:
        try:
            parse = pj.ParseOptions(explicit_schema=schema, unexpected_field_behavior="ignore")
            table = pj.read_json(pa.BufferReader(buf), read_options=options, parse_options=parse)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            table = None
        if table is not None and any(_all_null(table.column(i)) for i in range(table.num_columns)):
            table = None  # a field no message has: infer, to say which there are
    if table is None:
        try:
            table = pj.read_json(pa.BufferReader(buf), read_options=options)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            table = None
    if table is None or table.num_rows != count:
        _find_bad_json(path, topic, blobs)
        raise DataError(f"{path}: topic '{topic}': the JSON messages could not be read as one table")
    return table.to_struct_array()


def _all_null(col) -> bool:
    import pyarrow as pa
    import pyarrow.compute as pc

    if col.null_count == len(col):
        return True
    if pa.types.is_struct(col.type):
        return any(_all_null(pc.struct_field(col, [f.name])) for f in col.type)
    return False


def _find_bad_json(path: Path, topic: str, blobs: list) -> None:
    i = 0
    for arr in blobs:
        for value in arr.to_pylist():
            try:
                obj = json.loads(value)
            except (ValueError, UnicodeDecodeError) as exc:
                raise DataError(f"{path}: topic '{topic}', message {i + 1}: not valid JSON ({exc})") from None
            if not isinstance(obj, dict):
                raise DataError(f"{path}: topic '{topic}', message {i + 1}: a JSON {type(obj).__name__}, not an object")
            i += 1

