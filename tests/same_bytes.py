"""Byte-for-byte comparisons that fail fast and say where: digests, then the first differing record.

``assert a == b`` on multi-megabyte ``bytes`` makes pytest's assertion rewriting diff them with
difflib (tens of minutes); these helpers compare sha256 digests and, on a difference, name the
first differing MCAP record (index, opcode, topic, log time) or the first differing byte.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Iterator
from pathlib import Path

from mcap.stream_reader import StreamReader

from comgrasp.owner_mark import MARK_FILE, SIDECAR_SUFFIX


def digest(data: bytes | Path) -> str:
    """sha256 of bytes or of a file's contents."""
    raw = data.read_bytes() if isinstance(data, Path) else data
    return hashlib.sha256(raw).hexdigest()


def _records(raw: bytes) -> Iterator[object]:
    yield from StreamReader(io.BytesIO(raw), skip_magic=False, emit_chunks=False).records


def first_difference(a: bytes, b: bytes) -> str:
    """Where two byte strings first differ: an MCAP record when both parse, else an offset."""
    if a == b:
        return "identical"
    try:
        topics: dict[int, str] = {}
        for index, (x, y) in enumerate(zip(_records(a), _records(b), strict=False)):
            if type(x).__name__ == "Channel":
                topics[x.id] = x.topic  # type: ignore[attr-defined]
            if x != y:
                topic = topics.get(getattr(x, "channel_id", -1), "")
                stamp = getattr(x, "log_time", None)
                where = f" on {topic}" if topic else ""
                when = f" at log_time {stamp}" if stamp is not None else ""
                return f"record {index} ({type(x).__name__}{where}{when}) differs"
    except Exception:  # not MCAP, or damaged: fall back to bytes
        pass
    n = min(len(a), len(b))
    offset = next((i for i in range(n) if a[i] != b[i]), n)
    return f"byte {offset} differs (sizes {len(a)} and {len(b)})"


def assert_same_bytes(a: bytes | Path, b: bytes | Path, what: str = "") -> None:
    """Fail with the first differing record when ``a`` and ``b`` differ; never diff in pytest."""
    raw_a = a.read_bytes() if isinstance(a, Path) else a
    raw_b = b.read_bytes() if isinstance(b, Path) else b
    if digest(raw_a) != digest(raw_b):
        label = what or (a.name if isinstance(a, Path) else "bytes")
        raise AssertionError(f"{label}: {first_difference(raw_a, raw_b)}")


def is_owner_mark(name: str) -> bool:
    """Whether a file name is one of comgrasp's ownership marks (comgrasp.owner_mark)."""
    base = name.rsplit("/", 1)[-1]
    return base == MARK_FILE or (base.startswith(".") and base.endswith(SIDECAR_SUFFIX))


def without_new_marks(fresh: dict[str, bytes], kept: dict[str, bytes]) -> dict[str, bytes]:
    """``fresh`` less the ownership marks ``kept`` lacks: what was committed before marks
    existed compares with a regeneration that has them (a mark only restates the files)."""
    return {n: d for n, d in fresh.items() if n in kept or not is_owner_mark(n)}


def assert_same_trees(a: Path, b: Path, what: str = "", *, new_marks_ok: bool = False) -> None:
    """The same file names under two folders, each file byte-for-byte the same.

    With ``new_marks_ok``, ownership marks in ``b`` that ``a`` (committed before marks
    existed) lacks are left out.
    """
    names_a = sorted(p.name for p in a.iterdir())
    names_b = sorted(
        p.name
        for p in b.iterdir()
        if not (new_marks_ok and is_owner_mark(p.name) and not (a / p.name).exists())
    )
    if names_a != names_b:
        raise AssertionError(f"{what or a.name}: files differ: {names_a} vs {names_b}")
    for name in names_a:
        assert_same_bytes(a / name, b / name, f"{what or a.name}/{name}")
