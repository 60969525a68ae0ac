"""Where the project looks for data when a command is not given a path."""

from __future__ import annotations

import os
from pathlib import Path


def DefaultDataRoot() -> Path:
    """`$HRC_DATA_DIR`, else `<repository>/../shared/data`."""
    env = os.environ.get("HRC_DATA_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data"
