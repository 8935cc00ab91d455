"""Independent truth for the bag tests: what the ``mcap`` and ``rosbags`` libraries read from a bag, and
the chunk layout of an MCAP file as ``mcap``'s own reader sees it (none of it goes through rukf_ros.bag)."""
import io
from pathlib import Path
from typing import NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from rosbags.rosbag2 import Reader as RosbagsReader

Item = tuple[str, int, bytes]   # (topic, log_time_ns, serialized message)


class ChunkInfo(NamedTuple):
    offset: int                 # of the chunk record (its opcode byte)
    length: int                 # of the whole record
    messages: list[Item]        # in the chunk's order
    defines_channels: bool      # holds schema or channel records


def chunk_layout(mcap_path) -> list[ChunkInfo]:
    """Every chunk of a complete MCAP file, in file order, from the chunk indexes of its summary."""
    data = Path(mcap_path).read_bytes()
    summary = make_reader(io.BytesIO(data)).get_summary()
    out = []
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        start = index.chunk_start_offset
        chunk = Chunk.read(ReadDataStream(io.BytesIO(data[start + 9:start + index.chunk_length])))
        records = breakup_chunk(chunk, validate_crc=True)
        messages = [(summary.channels[r.channel_id].topic, r.log_time, bytes(r.data))
                    for r in records if isinstance(r, Message)]
        out.append(ChunkInfo(start, index.chunk_length, messages,
                             any(isinstance(r, (Schema, Channel)) for r in records)))
    return out


def summary_start(mcap_path) -> int:
    """Where the summary section of a complete MCAP file starts (its footer's summary_start)."""
    data = Path(mcap_path).read_bytes()
    return int.from_bytes(data[-8 - 20:-8 - 12], 'little')


def read_with_mcap(bag) -> list[Item]:
    """All messages of every .mcap file of ``bag`` in file order, through mcap's indexed reader with
    CRC validation."""
    items = []
    for path in sorted(Path(bag).glob('*.mcap')):
        with open(path, 'rb') as stream:
            reader = make_reader(stream, validate_crcs=True)
            items += [(channel.topic, message.log_time, bytes(message.data))
                      for _, channel, message in reader.iter_messages(log_time_order=False)]
    return items


def read_with_rosbags(bag) -> list[Item]:
    """All messages of ``bag`` through rosbags (metadata.yaml and the MCAP summaries)."""
    with RosbagsReader(Path(bag)) as reader:
        return [(connection.topic, timestamp, bytes(data)) for connection, timestamp, data in reader.messages()]
