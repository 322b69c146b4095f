"""What code made a run: shared by the experiment drivers that log their sweeps
(``screens/run.py``, ``positive_control/run.py``)."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def git_commit(root: Path = ROOT) -> str:
    """The checkout's HEAD, with ``+uncommitted`` when tracked files differ from it (the code that
    trains is then not the commit alone); ``unknown`` outside a git checkout."""
    r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True)
    head = r.stdout.strip() or "unknown"
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                           text=True).stdout.strip()
    return head + ("+uncommitted" if dirty else "")
