"""What every `navren bench …` verb shares: the machine it ran on and the JSON it writes."""

import json
import os
import platform
from pathlib import Path


def cpu_kind() -> str:
    """The CPU's model and widest vector unit: torch picks float kernels by them (docs/architecture.md, Denormals)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown CPU"
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    flags = fields.get("flags", "").split()
    vector = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return f"{fields.get('model name', platform.processor() or 'unknown CPU')} ({vector})"


def machine() -> str:
    return f"{platform.machine()} {os.cpu_count()} cores, {cpu_kind()}, {platform.platform()}"


def write_json(path: str | Path, result: dict) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(result, indent=2))
    return p
