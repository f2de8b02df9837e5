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


def previous(path) -> Path:
    """Where the checkpoint before `path` is kept: <path>.prev (a pair like it)."""
    p = Path(path)
    return p.with_name(p.name + ".prev")


def keep_previous(path) -> None:
    """Moves the pair at `path` to previous(path) before a new save, so that a save torn by a crash
    (or a file damaged later) leaves the one before it to restore."""
    old, new = pair_paths(path), pair_paths(previous(path))
    if all(f.is_file() for f in old):
        for a, b in zip(old, new):
            a.replace(b)


def resolve_learner(given: str | Path, data_dir: str | Path = "data") -> Path:
    """A learner checkpoint from what a user is likely to type: the pair's stem (…/S/learner), either
    of its files, the folder holding it (data/checkpoints/S), or a session id (S)."""
    p = Path(given)
    stem = p.with_suffix("") if p.suffix in (".json", ".safetensors") else p
    for c in (stem, p / "learner", Path(data_dir) / "checkpoints" / str(given) / "learner"):
        if all(f.is_file() for f in pair_paths(c)):
            return c
    raise MissingCheckpoint(f"no learner checkpoint at {str(given)!r}: give the pair's stem "
                            "(data/checkpoints/S/learner, for learner.json + learner.safetensors), the folder "
                            f"that holds it, or a session id with a checkpoint in {Path(data_dir) / 'checkpoints'}")
