"""Read an exported MCAP back, CRCs checked, messages decoded: for tests, benchmarks and scripts."""

from __future__ import annotations

import json
import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory


class JsonDecoderFactory(McapDecoderFactory):
    def decoder_for(self, message_encoding: str, schema: Schema | None):
        return json.loads if message_encoding == "json" else None


@dataclass
class Message:
    topic: str
    schema: str
    log_time: int
    publish_time: int
    value: Any  # decoded protobuf message, or a dict for JSON channels


@dataclass
class Contents:
    library: str
    profile: str
    messages: list[Message] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)  # from the summary's statistics
    schemas: dict[str, tuple[str, str]] = field(default_factory=dict)  # topic -> (name, encoding)
    compression: set[str] = field(default_factory=set)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    data_crc: int = 0  # the DataEnd record's data-section CRC (checked when not 0)

    def topic(self, name: str) -> list[Message]:
        return [m for m in self.messages if m.topic == name]

    def by_time(self, name: str) -> dict[int, Message]:
        return {m.log_time: m for m in self.topic(name)}


_MAGIC = b"\x89MCAP0\r\n"
_FOOTER = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END = 1 + 8 + 4  # opcode, length, data_section_crc
_OP_DATA_END, _OP_FOOTER = 0x0F, 0x02


def data_section_crc(path: str | Path) -> tuple[int, int]:
    """(CRC recorded in the DataEnd record, CRC32 of the data section's bytes as they are).

    The mcap reader checks chunk and summary CRCs but not this one, so it is recomputed here:
    it covers every byte from the start of the file (leading magic included) up to the DataEnd
    record, which sits just before the summary section (or the footer when there is no summary)."""
    data = Path(path).read_bytes()
    end = len(data) - len(_MAGIC) - _FOOTER
    if data[: len(_MAGIC)] != _MAGIC or data[end] != _OP_FOOTER or data[-len(_MAGIC):] != _MAGIC:
        raise ValueError(f"{path}: not a complete MCAP file (magic or footer missing)")
    summary_start = struct.unpack_from("<Q", data, end + 9)[0]
    data_end = (summary_start or end) - _DATA_END
    if data_end < len(_MAGIC) or data[data_end] != _OP_DATA_END:
        raise ValueError(f"{path}: no DataEnd record before the summary section")
    recorded = struct.unpack_from("<I", data, data_end + 9)[0]
    return recorded, zlib.crc32(data[:data_end]) & 0xFFFFFFFF


def read_mcap(path: str | Path) -> Contents:
    """Every message of the file, in log-time order, decoded; raises on any CRC mismatch
    (chunks, summary, and the data section when the file records its CRC)."""
    recorded, actual = data_section_crc(path)
    if recorded and recorded != actual:
        raise ValueError(f"{path}: data section CRC {actual:#010x} does not match the recorded {recorded:#010x}")
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        out = Contents(library=header.library, profile=header.profile, data_crc=recorded)
        if summary is not None:
            topics = {cid: ch.topic for cid, ch in summary.channels.items()}
            if summary.statistics is not None:
                counts: dict[str, int] = defaultdict(int)
                for cid, n in summary.statistics.channel_message_counts.items():
                    counts[topics[cid]] += n
                out.counts = dict(counts)
            for ch in summary.channels.values():
                sc = summary.schemas.get(ch.schema_id)
                out.schemas[ch.topic] = (sc.name if sc else "", sc.encoding if sc else "")
            out.compression = {ci.compression for ci in summary.chunk_indexes}
        decoded = reader.iter_decoded_messages(log_time_order=True)
        for schema, channel, message, value in decoded:
            out.messages.append(Message(channel.topic, schema.name if schema else "",
                                        message.log_time, message.publish_time, value))
        out.metadata = [(r.name, dict(r.metadata)) for r in reader.iter_metadata()]
    return out


def summary_text(path: str | Path) -> str:
    """What ``python -m lcprep.mcap.readback FILE`` prints: library, topics, counts, metadata."""
    c = read_mcap(path)
    times = [m.log_time for m in c.messages]
    lines = [f"{path}: library {c.library!r}, chunks {sorted(c.compression)}, "
             f"{len(c.messages)} messages"
             + (f", {(max(times) - min(times)) / 1e9:.1f} s" if times else "")]
    for topic in sorted(c.counts):
        name, enc = c.schemas.get(topic, ("", ""))
        lines.append(f"  {topic:24s} {c.counts[topic]:7d}  {name} [{enc}]")
    for name, record in c.metadata:
        lines.append(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in sorted(record.items())))
    return "\n".join(lines)

