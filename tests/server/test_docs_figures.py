"""Figures in docs/architecture.md that a file of the repository states are held to that file."""

import json
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DOC = (REPO / "docs" / "architecture.md").read_text()
WEIGHTS = REPO / "server" / "depth" / "weights"


def test_the_depth_networks_size_is_the_shipped_checkpoints():
    params = json.loads((WEIGHTS / "depthnet.json").read_text())["params"]
    said = re.search(r"([\d,]+) parameters \(`params` in `server/depth/weights/depthnet.json`\)", DOC)
    assert said and int(said.group(1).replace(",", "")) == params
    mb = re.search(r"in a\s+([\d.]+) MB fp16 checkpoint", DOC)
    assert mb and float(mb.group(1)) == round((WEIGHTS / "depthnet.safetensors").stat().st_size / 1e6, 2)


def test_the_doc_cites_no_document_outside_the_repository():
    assert "DESIGN" not in DOC, "cite docs/architecture.md's own sections"
