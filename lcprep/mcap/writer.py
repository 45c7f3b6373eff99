"""A thin, deterministic, atomic wrapper around ``mcap.writer.Writer``.

The file appears under its final name only after ``finish()`` (an unfinished MCAP cannot be read),
channels and schemas are registered on first use, and nothing time- or host-dependent is written:
the library string names lcprep only, so two runs over the same input give identical bytes.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

from google.protobuf.message import Message
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from lcprep._version import __version__
from lcprep.io.atomic import atomic_path

LIBRARY = f"lcprep {__version__}"
CHUNK_SIZE = 4 << 20  # 4 MiB: coarse enough for zstd to pay, fine enough for Foxglove to seek


class McapFile:
    """Use as ``with McapFile(path) as f: f.proto(...); f.json(...)``; renamed into place on success."""

    def __init__(self, path: str | Path, chunk_size: int = CHUNK_SIZE):
        self.path = Path(path)
        self._commit = contextlib.ExitStack()  # atomic_path: renamed into place on a clean exit
        self._chunk_size = chunk_size
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._fh = None
        self._writer: Writer | None = None

    def __enter__(self) -> McapFile:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self._commit.enter_context(atomic_path(self.path))
        self._fh = open(tmp, "wb")  # noqa: SIM115 - closed in __exit__
        # Data-section CRC on (the library leaves it 0 by default): a reader can check the whole
        # data section, not only each chunk, and CRC-checking tools report no unchecked section.
        self._writer = Writer(self._fh, chunk_size=self._chunk_size, compression=CompressionType.ZSTD,
                              enable_crcs=True, enable_data_crcs=True)
        self._writer.start(profile="", library=LIBRARY)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._fh is not None and self._writer is not None
        try:
            try:
                if exc_type is None:
                    self._writer.finish()
            finally:
                self._fh.close()
        except BaseException as err:  # finishing failed: the temp file goes, nothing is renamed
            self._commit.__exit__(type(err), err, err.__traceback__)
            raise
        self._commit.__exit__(exc_type, exc, tb)  # renamed into place, or removed after an error

    @property
    def message_counts(self) -> dict[str, int]:
        return dict(self._counts)

    def _channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                 message_encoding: str) -> int:
        assert self._writer is not None, "McapFile used outside its with-block"
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = self._writer.register_schema(schema_name, schema_encoding, schema_data)
                self._schemas[schema_name] = sid
            cid = self._writer.register_channel(topic, message_encoding, sid)
            self._channels[topic] = cid
        return cid

    def _add(self, cid: int, topic: str, log_time: int, data: bytes) -> None:
        assert self._writer is not None
        seq = self._counts.get(topic, 0)
        # publish_time = log_time: Foxglove plays back by log time and nothing here has a
        # separate publication instant.
        self._writer.add_message(cid, log_time=log_time, data=data, publish_time=log_time, sequence=seq)
        self._counts[topic] = seq + 1

    def proto(self, topic: str, msg: Message, log_time: int) -> None:
        cls = type(msg)
        name = cls.DESCRIPTOR.full_name
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic, name, SchemaEncoding.Protobuf,
                                build_file_descriptor_set(cls).SerializeToString(deterministic=True),
                                MessageEncoding.Protobuf)
        self._add(cid, topic, log_time, msg.SerializeToString(deterministic=True))

    def json(self, topic: str, schema: dict[str, Any], obj: dict[str, Any], log_time: int) -> None:
        cid = self._channels.get(topic)
        if cid is None:
            blob = json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()
            cid = self._channel(topic, schema["title"], SchemaEncoding.JSONSchema, blob,
                                MessageEncoding.JSON)
        self._add(cid, topic, log_time, json.dumps(obj, sort_keys=True, separators=(",", ":")).encode())

    def metadata(self, name: str, record: dict[str, Any]) -> None:
        assert self._writer is not None
        # MCAP metadata is str -> str; non-strings go in as compact JSON so lists survive.
        self._writer.add_metadata(name, {k: v if isinstance(v, str) else
                                         json.dumps(v, sort_keys=True, separators=(",", ":"))
                                         for k, v in record.items()})
