import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    import torch

    torch.set_num_threads(1)


def run_module(module: str, *args: str, cwd: Path | None = None, timeout: float = 600):
    """Run ``python -m module args`` the way a user would; returns the CompletedProcess."""
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=cwd or ROOT, capture_output=True, text=True, timeout=timeout,
    )


def random_levels(rng: np.random.Generator, h: int, w: int, spread: int = 3) -> np.ndarray:
    return rng.integers(-spread, spread + 1, size=(h, w)).astype(np.int64)
