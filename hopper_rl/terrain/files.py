"""Level maps from files: CSV (integers, comma-separated; line i is row y = i, column j is x = j)
or NumPy ``.npy`` (a 2-D integer array). Every malformed file is a :class:`HopperError` naming the
problem and, for CSV, the line."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hopper_rl.errors import HopperError
from hopper_rl.terrain.level_map import Terrain


def _parse_int(token: str, line_no: int, col: int, path: Path) -> int:
    token = token.strip()
    try:
        return int(token)
    except ValueError:
        pass
    try:
        value = float(token)
    except ValueError:
        raise HopperError(
            f"{path}: line {line_no}, column {col + 1}: {token!r} is not an integer level"
        ) from None
    if not np.isfinite(value):
        raise HopperError(f"{path}: line {line_no}, column {col + 1}: level is {token}")
    raise HopperError(f"{path}: line {line_no}, column {col + 1}: {token!r} is not an integer level")


def read_csv_levels(path: Path) -> np.ndarray:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise HopperError(f"{path}: not a text CSV file") from None
    rows: list[list[int]] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        rows.append([_parse_int(t, line_no, c, path) for c, t in enumerate(line.split(","))])
        if len(rows[-1]) != len(rows[0]):
            raise HopperError(
                f"{path}: ragged map: line {line_no} has {len(rows[-1])} values, "
                f"the first row has {len(rows[0])}"
            )
    if not rows:
        raise HopperError(f"{path}: map file is empty")
    return np.array(rows, dtype=np.int64)


def read_npy_levels(path: Path) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise HopperError(f"{path}: not a readable .npy array ({exc})") from None
    if array.ndim != 2 or array.size == 0:
        raise HopperError(f"{path}: map must be a non-empty 2-D array, got shape {array.shape}")
    if np.issubdtype(array.dtype, np.floating):
        if not np.all(np.isfinite(array)):
            raise HopperError(f"{path}: map holds NaN or infinite values")
        if not np.all(array == np.round(array)):
            raise HopperError(f"{path}: map holds non-integer levels")
        array = array.astype(np.int64)
    elif not np.issubdtype(array.dtype, np.integer):
        raise HopperError(f"{path}: map dtype {array.dtype} is not integer")
    return array.astype(np.int64)


def load_levels(path: str | Path) -> np.ndarray:
    """Read a level map from ``.csv`` or ``.npy``."""
    if path is None or str(path) == "" or str(path) == "None":
        raise HopperError("terrain.path is not set: give terrain.path=FILE.csv or FILE.npy")
    path = Path(path)
    if not path.is_file():
        raise HopperError(f"map file not found: {path}")
    if path.suffix.lower() == ".npy":
        return read_npy_levels(path)
    return read_csv_levels(path)


def from_file(
    path: str, start: Sequence[int] | None = None, goal: Sequence[int] | None = None
) -> Terrain:
    """A terrain from a map file; start and goal come from the config."""
    if start is None or goal is None:
        raise HopperError("a file terrain needs terrain.start=[x,y] and terrain.goal=[x,y]")
    return Terrain(load_levels(path), tuple(start), tuple(goal), name=Path(path).stem)


def save_csv(levels: np.ndarray, path: str | Path) -> None:
    np.savetxt(path, np.asarray(levels, dtype=np.int64), fmt="%d", delimiter=",")
