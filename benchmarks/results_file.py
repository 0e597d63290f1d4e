"""Writing a benchmark's results: one JSON document, its folder made if needed."""
from __future__ import annotations

import json
import os


def write_results(path: str | None, indent: int = 2, **document) -> None:
    """Write ``document`` (its parts by name: meta, results, ...) as JSON to ``path``;
    nothing if ``path`` is None (no --out given)."""
    if not path:
        return
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w") as f:
        json.dump(document, f, indent=indent)
