"""The per-job JSON files (``summary.json``, ``failed.json``, ``interrupted.json``), written once here.

Atomically (a temporary file, then a rename): a job killed mid-write leaves the previous file or
the new one, never half of one, and readers (the sweep report, ``resume=true``, analysis) never see
a torn file. Torch-free, so the entry points can write ``failed.json`` before importing torch."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)
