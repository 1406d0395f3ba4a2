"""The grammar of a sweep's values, ``V1,V2`` and ``NAME=V1,V2``, spoken by ``comgrasp ablate``
and :meth:`comgrasp.analysis.learning.ablation.AblationGrid.parse` alike.

Pure string parsing without numpy, so the command line can refuse a malformed value before
the analysis is imported.
"""

from __future__ import annotations

from collections.abc import Sequence


def parse_values(text: str, what: str) -> list[float]:
    """``"V1,V2,..."`` as floats (the grammar of ``--alpha``, ``--gamma`` and each
    ``NAME=V1,V2``); ValueError naming ``what`` and the text when one is not a number."""
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        msg = f"{what}: not a comma-separated list of numbers: {text!r}"
        raise ValueError(msg) from None


def parse_sweep(items: Sequence[str] | None, option: str) -> dict[str, list[float]]:
    """``NAME=V1,V2`` items (``--reward`` of ``comgrasp ablate``) as {name: [values]};
    ValueError naming ``option`` and the malformed item."""
    out: dict[str, list[float]] = {}
    for item in items or []:
        name, sep, values = item.partition("=")
        if not sep or not name.strip() or not values.strip():
            msg = f"{option} expects NAME=VALUE[,VALUE...], got {item!r}"
            raise ValueError(msg)
        out[name.strip()] = parse_values(values, f"{option} {name.strip()}")
    return out


__all__ = ["parse_sweep", "parse_values"]
