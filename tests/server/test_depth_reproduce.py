"""The shipped depth checkpoint names the commands that made it, and the README gives the same ones."""

import json
import re
from pathlib import Path

from server.cli.depth import REPRODUCE

ROOT = Path(__file__).resolve().parents[2]


def _commands(text: str) -> list[str]:
    return [re.sub(r"\s+", " ", c).strip() for c in text.split("&&")]


def test_the_checkpoint_records_the_reproduce_chain():
    meta = json.loads((ROOT / "server/depth/weights/depthnet.json").read_text())["meta"]
    assert meta["dataset"]["reproduce"] == REPRODUCE
    last = _commands(REPRODUCE)[-1]
    assert last.endswith("--out server/depth/weights/depthnet")
    # the last stage's recorded command is the chain's last step, up to its paths
    assert meta["command"].split("--init")[0].split("--data")[1] == last.split("--init")[0].split("--data")[1]


def test_the_readme_gives_every_step_of_the_chain():
    readme = (ROOT / "README.md").read_text()
    block = re.sub(r"\\\n\s*", "", readme).replace(".venv/bin/navren", "navren")
    lines = {re.sub(r"\s+#.*$", "", line).strip() for line in block.splitlines()}
    for c in _commands(REPRODUCE):
        assert c in lines, f"README lacks: {c}"
