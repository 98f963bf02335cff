"""Split bytes into MAVLink frames without letting garbage cost valid frames.

mavutil feeds UDP into one byte-stream parser, so a garbage datagram that starts a bogus frame
swallows the valid frames of the following datagrams. Here every UDP datagram is parsed on its own
(`DatagramParser`), and serial bytes go through a resynchronising stream parser (`StreamParser`):
after any failure the scan moves on by one byte and looks for the next start marker, so a valid frame
is lost only if garbage physically overlaps it. pymavlink's `MAVLink.decode` checks length and
CRC (with CRC_EXTRA) of each candidate; signing is checked by the caller (see signing.py), never by
pymavlink, whose check mutates state before verifying.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.vehicle.mavlink import dialect

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
MAX_FRAME = 10 + 255 + 2 + 13  # longest MAVLink 2 frame (signed)


@dataclass
class ParseStats:
    """Counters of what the parser saw; all monotonic."""

    chunks: int = 0  # datagrams (UDP) or reads (serial)
    frames: int = 0  # decoded frames of known messages
    malformed: int = 0  # candidate frames that failed length/CRC/flags/decode
    garbage_bytes: int = 0  # bytes skipped while looking for a start marker
    unknown: int = 0  # well-formed frames of message ids this dialect does not know


@dataclass(frozen=True)
class Frame:
    """A decoded message together with its exact bytes on the wire (for signature checks)."""

    msg: dialect.MAVLink_message
    raw: bytes


def _frame_length(buf: bytes | bytearray, i: int) -> int:
    """Claimed length of the frame starting at buf[i]; 0 if the header is not complete yet, -1 if
    the header is impossible."""
    avail = len(buf) - i
    if buf[i] == MAGIC_V2:
        if avail < 3:
            return 0
        flags = buf[i + 2]
        if flags & ~0x01:
            return -1
        return 10 + buf[i + 1] + 2 + (13 if flags & 0x01 else 0)
    if avail < 2:
        return 0
    return 6 + buf[i + 1] + 2


def _next_marker(buf: bytes | bytearray, i: int) -> int:
    a = buf.find(MAGIC_V2, i)
    b = buf.find(MAGIC_V1, i)
    if a < 0:
        return b
    if b < 0:
        return a
    return min(a, b)


class _Scanner:
    def __init__(self) -> None:
        self._dec = dialect.MAVLink(None)
        self.stats = ParseStats()

    def _complete_frame_after(self, buf: bytes | bytearray, start: int) -> bool:
        """True if a complete, decodable frame of a known message starts at or after `start`."""
        k = _next_marker(buf, start)
        while k >= 0:
            length = _frame_length(buf, k)
            if length > 0 and k + length <= len(buf):
                try:
                    if not isinstance(self._dec.decode(bytearray(buf[k : k + length])), dialect.MAVLink_unknown):
                        return True
                except Exception:
                    pass
            k = _next_marker(buf, k + 1)
        return False

    def _scan(self, buf: bytes | bytearray, final: bool) -> tuple[list[Frame], int]:
        """Frames in buf; returns them and how many bytes were consumed (all of them if final)."""
        out: list[Frame] = []
        st = self.stats
        i, n = 0, len(buf)
        while i < n:
            j = _next_marker(buf, i)
            if j < 0:
                st.garbage_bytes += n - i
                return out, n
            st.garbage_bytes += j - i
            i = j
            length = _frame_length(buf, i)
            if length == 0 or (length > 0 and i + length > n):
                if not final and not self._complete_frame_after(buf, i + 1):
                    return out, i  # wait for the rest of this frame
                # Truncated at the end of a datagram, or a stream candidate that a complete valid
                # frame starts inside of (so it was garbage): move on.
                st.malformed += 1
                i += 1
                continue
            if length < 0:
                st.malformed += 1
                i += 1
                continue
            raw = bytes(buf[i : i + length])
            try:
                msg = self._dec.decode(bytearray(raw))
            except Exception:  # MAVError, struct errors, bad field values: all just malformed
                st.malformed += 1
                i += 1
                continue
            if isinstance(msg, dialect.MAVLink_unknown):
                # An unknown id has no CRC_EXTRA, so nothing proves this is a frame and not garbage
                # that overlaps the next real one: count it, then rescan from the next byte.
                st.unknown += 1
                i += 1
                continue
            st.frames += 1
            out.append(Frame(msg, raw))
            i += length
        return out, n


class DatagramParser(_Scanner):
    """Parses each datagram on its own: nothing carries over from one datagram to the next."""

    def parse(self, datagram: bytes) -> list[Frame]:
        self.stats.chunks += 1
        frames, _ = self._scan(datagram, final=True)
        return frames


class StreamParser(_Scanner):
    """Parses a byte stream (serial) with resynchronisation; keeps at most one partial frame."""

    def __init__(self) -> None:
        super().__init__()
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Frame]:
        self.stats.chunks += 1
        self._buf += data
        frames, used = self._scan(self._buf, final=False)
        del self._buf[:used]  # what is left is the start of one frame (< MAX_FRAME bytes)
        return frames
