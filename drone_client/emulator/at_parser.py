"""Parses AT command packets as the drone receives them.

A packet holds one or more `AT*NAME=seq[,arg...]` commands, each ended by `\r` (a `\n`
is tolerated). Arguments are integers (floats as int32 bits) or quoted strings. A
malformed command is reported and skipped; the rest of the packet still counts.
"""

import re
from dataclasses import dataclass

from drone_client.at import MAX_PACKET, bits_float

# name -> argument kinds after the sequence number ("i" integer, "f" float bits, "s" string)
ARITY = {
    "REF": "i", "PCMD": "iffff", "PCMD_MAG": "iffffff", "FTRIM": "", "CONFIG": "ss", "CONFIG_IDS": "sss",
    "CTRL": "ii", "COMWDG": "", "CALIB": "i", "LED": "ifi", "ANIM": "ii", "ZAP": "i", "PMODE": "i",
    "MISC": "iiii",
}
_CMD = re.compile(r"AT\*([A-Z_]+)=(-?\d+)((?:,[^\r\n]*)?)\Z")
_ARG = re.compile(r'\s*(?:"([^"]*)"|(-?\d+))\s*(?:,|\Z)')


class ATError(ValueError):
    pass


@dataclass(frozen=True)
class ATCommand:
    name: str
    seq: int
    args: tuple


def parse_packet(data: bytes) -> tuple[list[ATCommand], list[str]]:
    """(commands, errors): each error names the command and what is wrong with it."""
    if len(data) > MAX_PACKET:
        return [], [f"packet of {len(data)} bytes exceeds {MAX_PACKET}"]
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as e:
        return [], [f"packet is not ASCII (byte 0x{data[e.start]:02x} at {e.start})"]
    cmds, errors = [], []
    pieces = re.split(r"[\r\n]", text)
    if pieces and pieces[-1]:
        errors.append(f"unterminated command {pieces[-1][:40]!r} (no \\r)")
    for piece in pieces[:-1]:
        if not piece:
            continue
        try:
            cmds.append(parse_command(piece))
        except ATError as e:
            errors.append(str(e))
    return cmds, errors


def parse_command(text: str) -> ATCommand:
    m = _CMD.match(text)
    if not m:
        raise ATError(f"not an AT command: {text[:40]!r}")
    name, seq, rest = m.group(1), int(m.group(2)), m.group(3)
    if name not in ARITY:
        raise ATError(f"AT*{name}: unknown command")
    if seq < 1:
        raise ATError(f"AT*{name}: sequence number {seq} < 1")
    raw = _split_args(name, rest[1:]) if rest else []
    kinds = ARITY[name]
    if len(raw) != len(kinds):
        raise ATError(f"AT*{name}: {len(raw)} arguments after the sequence number, expected {len(kinds)}")
    args = []
    for i, (kind, (s, n)) in enumerate(zip(kinds, raw)):
        if kind == "s":
            if s is None:
                raise ATError(f"AT*{name}: argument {i + 1} must be a quoted string")
            args.append(s)
            continue
        if n is None:
            raise ATError(f"AT*{name}: argument {i + 1} must be an integer, got a string")
        v = int(n)
        if not -2**31 <= v < 2**32:
            raise ATError(f"AT*{name}: argument {i + 1} ({v}) does not fit 32 bits")
        if kind == "f":
            f = bits_float(v if v < 2**31 else v - 2**32)
            if f != f:
                raise ATError(f"AT*{name}: argument {i + 1} is NaN")
            args.append(f)
        else:
            args.append(v)
    return ATCommand(name, seq, tuple(args))


def _split_args(name: str, rest: str) -> list[tuple[str | None, str | None]]:
    out, pos = [], 0
    while pos < len(rest):
        m = _ARG.match(rest, pos)
        if not m or m.end() == pos:
            raise ATError(f"AT*{name}: cannot read the arguments at {rest[pos:pos + 20]!r}")
        out.append((m.group(1), m.group(2)))
        pos = m.end()
    if rest.endswith(","):
        raise ATError(f"AT*{name}: empty last argument")
    return out
