"""``seatstack keygen PATH``: a new 256-bit device key for protocol version 2, written with
mode 0600 (docs/hardware.md, section 4). It prints the key's id, never the key."""
from __future__ import annotations

__all__ = ["add_parser", "run"]


def add_parser(p) -> None:
    p.add_argument("path", help="key file to write (refused if it exists, unless --force)")
    p.add_argument("--force", action="store_true", help="replace an existing key file")


def run(args) -> int:
    from seat_hardware.secure import KeyFileError, write_key_file

    from seatstack.errors import SeatstackError
    try:
        kid = write_key_file(args.path, force=args.force)
    except KeyFileError as exc:
        raise SeatstackError(str(exc)) from None          # one ERROR line, exit 2
    print(f"wrote key {kid:08x} to {args.path} (mode 0600); install the same file on the "
          "device and give the driver key_file:=" + str(args.path))
    return 0
