"""MAVLink 2 message signing (devguide "message_signing"): the key, signing outgoing frames,
checking incoming ones."""
from __future__ import annotations

import hashlib
import re
import struct
import time

from sitl.wire.protocol import SIGNING_EPOCH_S

__all__ = ["load_signing_key", "signing_timestamp_now", "Signing"]


def load_signing_key(path: str) -> bytes:
    """Read a 32-byte signing key from ``path``.

    The file holds either 64 hex digits (the raw key) or a passphrase; a passphrase becomes
    SHA-256(passphrase), which is what MAVProxy's ``signing setup PASSPHRASE`` uses, so the same
    text works on both ends. Raises ValueError for an empty file.
    """
    with open(path, "rb") as f:
        text = f.read().strip()
    if not text:
        raise ValueError(f"{path}: signing key file is empty")
    if re.fullmatch(rb"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text.decode())
    return hashlib.sha256(text).digest()


def signing_timestamp_now() -> int:
    """Signing timestamp (10 µs units since 2015-01-01) for the current wall clock."""
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)


class Signing:
    """A secret key plus the state that signs outgoing frames and checks incoming ones.

    Incoming: the signature must match and the timestamp must grow per (link_id, sysid, compid)
    stream; a new stream may be at most one minute behind our clock. Unlike pymavlink's check,
    the stream timestamp is only advanced by a frame whose signature is good, so forged frames
    cannot push a legitimate sender out.
    """

    def __init__(self, key: bytes, link_id: int = 0):
        if len(key) != 32:
            raise ValueError("signing key must be 32 bytes")
        self.key = key
        self.link_id = link_id
        self.timestamp = signing_timestamp_now()
        self._streams: dict[tuple[int, int, int], int] = {}

    def sign(self, frame: bytearray) -> None:
        """Append link_id, timestamp and signature to an (already flagged) frame."""
        self.timestamp = max(self.timestamp + 1, signing_timestamp_now())
        frame += struct.pack("<BQ", self.link_id, self.timestamp)[:7]
        frame += hashlib.sha256(self.key + frame).digest()[:6]

    def verify(self, frame: bytes, sysid: int, compid: int) -> bool:
        """True if the signed ``frame`` carries a good, fresh signature."""
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        if hashlib.sha256(self.key + frame[:-6]).digest()[:6] != frame[-6:]:
            return False
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return False                       # replayed or reordered
        elif ts + 60 * 100_000 < self.timestamp:
            return False                           # new stream, more than a minute old
        self._streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return True
