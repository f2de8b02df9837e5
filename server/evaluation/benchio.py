"""What every `navren bench …` verb shares: the machine it ran on and the JSON it writes."""

import json
import os
import platform
from pathlib import Path


def machine() -> str:
    return f"{platform.machine()} {os.cpu_count()} cores, {platform.processor() or platform.platform()}"


def write_json(path: str | Path, result: dict) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(result, indent=2))
    return p
