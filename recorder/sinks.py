"""Where records go: an MCAP file (the ``mcap`` writer) or Foxglove's WebSocket server (foxglove-sdk).

The file is written with the ``mcap`` library rather than foxglove-sdk's own MCAP sink because a
message's publish time (the onboard ``stamp``) and sequence must be set apart from its log time
(the ground's receive time); foxglove-sdk's channels take a log time only. Both sinks are written
from one thread (``recorder.tap``'s writer).
"""

from __future__ import annotations

import io
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import foxglove
from mcap.writer import CompressionType, Writer

from recorder.channels import RAW_SCHEMA_NAME, RECORDING_METADATA, ChannelSpec, Record

#: A chunk is closed at 1 MiB or after this many seconds, whichever comes first, so a recorder
#: killed without its clean close loses at most that much (the chunks before it stay readable).
CHUNK_MAX_AGE_S = 2.0
DEFAULT_FOXGLOVE_PORT = 8765


@dataclass(frozen=True)
class SinkStats:
    """What a sink took so far: messages and their bytes (uncompressed), per file its size on disk."""

    messages: int
    message_bytes: int
    file_bytes: int = 0


class McapSink:
    """An MCAP file with zstd-compressed chunks, indexes and a summary (written on ``close()``).

    Args:
        path: the file to create (it must not exist unless ``overwrite``).
        metadata: written as the ``era.recording`` metadata record (strings).
        overwrite: replace an existing file.
    """

    def __init__(self, path: str | os.PathLike, metadata: dict[str, str], overwrite: bool = False):
        self.path = Path(path)
        self._file = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115 - closed in close()
        self._stream = io.BufferedWriter(self._file, buffer_size=1 << 20)
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="era-teleop recorder (mcap)")
        self._writer.add_metadata(RECORDING_METADATA, metadata)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[ChannelSpec, int] = {}
        self._messages = 0
        self._bytes = 0
        self._chunk_started_s = time.monotonic()
        self._lock = threading.Lock()
        self._closed = False

    def _channel_id(self, spec: ChannelSpec) -> int:
        channel_id = self._channels.get(spec)
        if channel_id is None:
            schema_key = (spec.schema_name, spec.schema_encoding, spec.schema_data)
            schema_id = self._schemas.get(schema_key)
            if schema_id is None:
                schema_id = self._schemas[schema_key] = self._writer.register_schema(*schema_key)
            channel_id = self._channels[spec] = self._writer.register_channel(
                spec.topic, spec.message_encoding, schema_id
            )
        return channel_id

    def write(self, record: Record) -> None:
        with self._lock:
            if self._closed:
                return
            self._writer.add_message(
                self._channel_id(record.channel),
                log_time=record.log_time_ns,
                data=record.data,
                publish_time=max(0, record.publish_time_ns),
                sequence=record.sequence,
            )
            self._messages += 1
            self._bytes += len(record.data)
            if time.monotonic() - self._chunk_started_s > CHUNK_MAX_AGE_S:
                self._writer.flush()
                self._chunk_started_s = time.monotonic()

    def stats(self) -> SinkStats:
        with self._lock:
            size = self._stream.tell() if not self._closed else self.path.stat().st_size
            return SinkStats(self._messages, self._bytes, size)

    def close(self) -> None:
        """Finish the file: the last chunk, the indexes and the summary; then close it."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
                self._stream.flush()
            finally:
                self._file.close()


class FoxgloveSink:
    """foxglove-sdk's WebSocket server (Foxglove's live data source), one channel per record channel.

    Args:
        host: the address to serve on (default loopback only).
        port: the port (0: any free one; read ``port``).
        name: the server's name, shown in Foxglove.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_FOXGLOVE_PORT, name: str = "era-teleop"):
        self._context = foxglove.Context()
        self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context)
        self._channels: dict[ChannelSpec, foxglove.Channel] = {}
        self._messages = 0
        self._bytes = 0
        self._closed = False

    @property
    def port(self) -> int:
        return self._server.port

    def _channel(self, spec: ChannelSpec) -> foxglove.Channel:
        channel = self._channels.get(spec)
        if channel is None:
            schema = foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
            channel = self._channels[spec] = foxglove.Channel(
                spec.topic, schema=schema, message_encoding=spec.message_encoding, context=self._context
            )
        return channel

    def write(self, record: Record) -> None:
        """Serve the record live (raw samples are kept for the file only: Foxglove has no use for them)."""
        if self._closed or record.channel.schema_name == RAW_SCHEMA_NAME:
            return
        self._channel(record.channel).log(record.data, log_time=record.log_time_ns)
        self._messages += 1
        self._bytes += len(record.data)

    def stats(self) -> SinkStats:
        return SinkStats(self._messages, self._bytes)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for channel in self._channels.values():
            channel.close()
        self._server.stop()
