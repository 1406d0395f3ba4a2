"""The ``--json`` line of the commands that print one JSON object: strict JSON, keys sorted."""

from __future__ import annotations

import json
import math
from typing import Any

import typer


def json_safe(x: Any) -> Any:
    """JSON-safe: NaN/inf -> null, numpy scalars -> Python, tuples -> lists, keys -> str."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str | bytes):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def echo_json(obj: Any) -> None:
    """Print ``obj`` as one line of strict JSON (a value not measured is null, never NaN)."""
    typer.echo(json.dumps(json_safe(obj), sort_keys=True, allow_nan=False))


__all__ = ["echo_json", "json_safe"]
