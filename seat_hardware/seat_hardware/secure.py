"""Protocol version 2: authenticated frames on the actuator link, in the manner of AUTOSAR
SecOC (a freshness value and a truncated MAC on every frame). No ROS.

Each frame carries, after its payload (:mod:`.protocol`)::

    challenge u64 | freshness u64 | key id u32 | MAC 8 B | (CRC-32)

* **challenge**: the device's challenge, 64 random bits drawn when the device starts. The
  device puts it in every frame it sends; the host puts in every frame the challenge it
  answers. A frame of another challenge (an old handshake, a frame captured before the device
  restarted) is refused.
* **freshness**: a 64-bit counter per direction and challenge, +1 per frame sent, never
  reused; a receiver accepts a frame only if it is newer than the newest one it accepted.
  The device's status frames carry ``ack_freshness`` (the newest host value it accepted), so
  a host that restarts within a challenge continues above it.
* **key id**: which of the device's keys (up to two, during a rotation) made the MAC; the
  first 4 bytes of SHA-256("seatstack key id" | key), which says nothing useful about the
  key.
* **MAC**: HMAC-SHA-256 (RFC 2104, :func:`hmac.digest`) over every byte before it, truncated
  to its first 64 bits, under a key of the frame's direction derived from the device key
  (``HMAC(key, "seatstack v2 host->device")`` and ``... device->host``): a frame sent one way
  can never be taken for one sent the other way.

Keys: 256 bits per device, in a key file of one or two lines of 64 hex digits (the second is
the next key during a rotation), refused if group or others may read or write it
(:func:`load_keys`, as ssh refuses a private key); :func:`write_key_file` makes one with mode
0600 (``seatstack keygen``). A :class:`KeyRing` never shows its keys (its repr lists the ids).
"""
from __future__ import annotations

import enum
import hashlib
import hmac
import os
import stat

from .protocol import MAC_SIZE, SEC_FIELDS, Frame, FrameType

__all__ = ["KEY_SIZE", "KeyFileError", "FreshnessExhausted", "key_id", "load_keys",
           "write_key_file", "KeyRing", "SecureLink", "Auth", "HOST", "DEVICE", "mac"]

KEY_SIZE = 32                  # [bytes]: 256-bit device keys
_MAX_FRESH = (1 << 64) - 1
#: freshness values below the newest that are still told apart (seen: replayed; not seen:
#: reordered), as the anti-replay window of IPsec (RFC 4303, section 3.4.3)
WINDOW = 64
_WMASK = (1 << WINDOW) - 1
_H2D = b"seatstack v2 host->device"
_D2H = b"seatstack v2 device->host"
HOST, DEVICE = "host", "device"


class KeyFileError(ValueError):
    """A key file that cannot be used (one line naming the file and the remedy; never the
    key)."""


class FreshnessExhausted(RuntimeError):
    """A sender used its last freshness value of the challenge (2**64 - 1): it stops."""


class Auth(enum.IntEnum):
    """What a receiver makes of a version 2 frame."""

    OK = 0            # authentic and fresh (the newest so far): act on it
    AUTH_FAILED = 1   # no frame of this key: wrong key, altered bytes, unknown key id
    REPLAYED = 2      # authentic but not fresh: of another challenge, seen before, or older
                      # than the window
    LATE = 3          # authentic, of the challenge, never seen, but older than the newest:
                      # reordered on the link (counted as such, never acted on)


def key_id(key: bytes) -> int:
    """The 32-bit id of a key (u32 of the first 4 bytes of SHA-256("seatstack key id" | key))."""
    return int.from_bytes(hashlib.sha256(b"seatstack key id" + key).digest()[:4], "little")


def mac(key: bytes, data: bytes) -> bytes:
    """HMAC-SHA-256 of ``data`` under ``key``, truncated to :data:`MAC_SIZE` bytes."""
    return hmac.digest(key, data, "sha256")[:MAC_SIZE]


def load_keys(path: str | os.PathLike) -> tuple[bytes, ...]:
    """The one or two 256-bit keys of a key file.

    Raises
    ------
    KeyFileError
        A missing file, one that group or others may read or write, not a regular file, or
        not 1-2 lines of 64 hex digits (``#`` comments allowed).
    """
    p = os.fspath(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        raise KeyFileError(f"key file {p}: no such file (make one with `seatstack keygen "
                           f"{p}` and install the same key on the device)") from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: cannot open: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"key file {p}: not a regular file")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise KeyFileError(f"key file {p}: mode {mode:04o} lets group or others read or "
                               f"write it; refused (chmod 600 {p})")
        text = os.read(fd, 4096).decode("ascii", errors="replace")
    finally:
        os.close(fd)
    keys = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            key = bytes.fromhex(line)
        except ValueError:
            key = b""
        if len(key) != KEY_SIZE:
            raise KeyFileError(f"key file {p}, line {n}: expected {2 * KEY_SIZE} hex digits "
                               f"(a {8 * KEY_SIZE}-bit key)")
        keys.append(key)
    if not 1 <= len(keys) <= 2:
        raise KeyFileError(f"key file {p}: holds {len(keys)} keys, expected 1 (or 2 during "
                           "a rotation: the current key first)")
    return tuple(keys)


def write_key_file(path: str | os.PathLike, force: bool = False) -> int:
    """Write a new random 256-bit key (:func:`os.urandom`) to ``path`` with mode 0600;
    return its id. Refuses to replace a file unless ``force``.

    Raises
    ------
    KeyFileError
        The file exists (without ``force``) or cannot be written.
    """
    p = os.fspath(path)
    key = os.urandom(KEY_SIZE)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    try:
        fd = os.open(p, flags | getattr(os, "O_NOFOLLOW", 0), 0o600)
    except FileExistsError:
        raise KeyFileError(f"key file {p}: exists; refusing to replace a key (--force)") \
            from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: cannot write: {exc.strerror}") from None
    try:
        os.fchmod(fd, 0o600)         # an existing file (force) keeps no wider mode
        os.write(fd, (key.hex() + "\n").encode("ascii"))
    finally:
        os.close(fd)
    return key_id(key)


class KeyRing:
    """A device's keys (one, or two during a rotation; the first is the one it sends with
    until a peer authenticates with the other), with the per-direction keys derived from
    each."""

    def __init__(self, keys) -> None:
        keys = tuple(keys)
        if not 1 <= len(keys) <= 2 or any(len(k) != KEY_SIZE for k in keys):
            raise ValueError(f"a key ring holds 1 or 2 keys of {KEY_SIZE} bytes")
        self.ids = tuple(key_id(k) for k in keys)
        self._dir = {i: (hmac.digest(k, _H2D, "sha256"), hmac.digest(k, _D2H, "sha256"))
                     for i, k in zip(self.ids, keys)}

    @classmethod
    def from_file(cls, path) -> "KeyRing":
        return cls(load_keys(path))

    def describe(self) -> str:
        """The key ids, e.g. ``key 3f9a01c2`` (safe to log)."""
        return ", ".join(f"key {i:08x}" for i in self.ids)

    def __repr__(self) -> str:
        return f"KeyRing({self.describe()})"

    def direction_key(self, kid: int, host_to_device: bool) -> bytes | None:
        """The derived key of one direction for key id ``kid`` (None: not in the ring)."""
        pair = self._dir.get(kid)
        return None if pair is None else pair[0 if host_to_device else 1]


class SecureLink:
    """One end's version 2 state: what it seals frames with and what it accepts.

    Parameters
    ----------
    ring : KeyRing
    role : ``"host"`` or ``"device"``
    challenge : int, optional
        Device: its challenge (64 random bits by default). Host: learnt from the device.

    Notes
    -----
    The device acts on a host frame only if it is authentic, of its challenge and fresher
    than the last one it accepted. A frame older than the newest is told apart within a
    window of :data:`WINDOW` values: seen before (``replayed``) or not (``LATE``, reordered
    on the link; the caller counts it as a reorder and does not act on it). The host, until it is :attr:`locked` (its HOST_READY was
    answered by a measurement), adopts the challenge of an authentic device *status* frame
    and continues its own counter above that status's ``ack_freshness``; once locked it
    accepts only its challenge. Counts ``auth_failed``, ``replayed`` and ``accepted``.
    """

    def __init__(self, ring: KeyRing, role: str, challenge: int | None = None) -> None:
        if role not in (HOST, DEVICE):
            raise ValueError(f"role must be host or device, got {role!r}")
        self.ring = ring
        self.role = role
        self.host = role == HOST
        if challenge is None:
            challenge = int.from_bytes(os.urandom(8), "little") if not self.host else 0
        self.challenge = challenge
        self.locked = not self.host
        self.tx_fresh = 0            # the last freshness value sent
        self.rx_fresh = 0            # the newest freshness value accepted from the peer
        self._seen = 0               # bit i: value rx_fresh - i was received
        self.tx_key = ring.ids[0]
        self.auth_failed = 0
        self.replayed = 0
        self.late = 0
        self.accepted = 0

    def seal(self, data: bytes, kid: int | None = None) -> bytes:
        """The security fields and MAC to append to ``data`` (header and payload); uses the
        next freshness value. ``kid``: seal with that key (default :attr:`tx_key`)."""
        if self.tx_fresh >= _MAX_FRESH:
            raise FreshnessExhausted("freshness counter exhausted: a new challenge is needed")
        self.tx_fresh += 1
        kid = self.tx_key if kid is None else kid
        fields = SEC_FIELDS.pack(self.challenge, self.tx_fresh, kid)
        return fields + mac(self.ring.direction_key(kid, self.host), data + fields)

    def authentic(self, frame: Frame) -> bool:
        """True if ``frame`` is version 2 and its MAC is right under one of the ring's keys
        for the peer's direction (constant-time comparison)."""
        sec = frame.sec
        if sec is None:
            return False
        k = self.ring.direction_key(sec.key_id, not self.host)
        return k is not None and hmac.compare_digest(mac(k, sec.signed), sec.mac)

    def fresh(self, frame: Frame) -> Auth:
        """For an authentic frame: OK (and remember it), LATE or REPLAYED."""
        sec = frame.sec
        if sec.challenge != self.challenge:
            if self.host and not self.locked and frame.type is FrameType.STATUS:
                self.challenge = sec.challenge                       # a (new) device challenge
                self.rx_fresh = sec.freshness
                self._seen = 1
                self.tx_fresh = frame.payload.ack_freshness
                self.accepted += 1
                return Auth.OK
            self.replayed += 1
            return Auth.REPLAYED
        if sec.freshness <= self.rx_fresh:
            back = self.rx_fresh - sec.freshness
            if back >= WINDOW or self._seen >> back & 1:
                self.replayed += 1
                return Auth.REPLAYED
            self._seen |= 1 << back
            self.late += 1
            return Auth.LATE
        shift = sec.freshness - self.rx_fresh
        self._seen = ((self._seen << shift) | 1) & _WMASK if shift < WINDOW else 1
        self.rx_fresh = sec.freshness
        if self.host:
            if frame.type is FrameType.STATUS:
                self.tx_fresh = max(self.tx_fresh, frame.payload.ack_freshness)
        else:
            self.tx_key = sec.key_id        # answer with the key the host uses (rotation)
        self.accepted += 1
        return Auth.OK

    def check(self, frame: Frame) -> Auth:
        """:meth:`authentic`, then :meth:`fresh`; counts the refusals."""
        if not self.authentic(frame):
            self.auth_failed += 1
            return Auth.AUTH_FAILED
        return self.fresh(frame)

    def counters(self) -> dict:
        return dict(auth_failed=self.auth_failed, replayed=self.replayed,
                    auth_late=self.late, auth_accepted=self.accepted)
