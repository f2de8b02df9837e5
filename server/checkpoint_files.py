"""The checkpoint-pair convention: <path>.safetensors (tensors) beside <path>.json (what they are)."""

import json
from pathlib import Path


class MissingCheckpoint(FileNotFoundError, ValueError):
    """A checkpoint pair lacks a file (a ValueError too, for callers that report bad input)."""


def pair_paths(path) -> tuple[Path, Path]:
    """(<path>.safetensors, <path>.json) for a checkpoint path given without suffix."""
    p = Path(path)
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


def read_pair_json(path, fmt: str, what: str) -> tuple[dict, Path]:
    """(the JSON half, the safetensors path) of a pair whose JSON says format `fmt`; clear errors otherwise."""
    st, js = pair_paths(path)
    if not js.is_file() or not st.is_file():
        raise MissingCheckpoint(f"{what} {Path(path)} needs {js.name} and {st.name}")
    try:
        info = json.loads(js.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"{js} is not a {what} JSON: {e}") from None
    if not isinstance(info, dict) or info.get("format") != fmt:
        got = info.get("format") if isinstance(info, dict) else None
        raise ValueError(f"{js} is not a {fmt} checkpoint (format {got!r})")
    return info, st
