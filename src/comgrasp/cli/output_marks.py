"""Is an existing file one comgrasp wrote? The marks of every single-file output.

``--overwrite`` replaces only our own, unchanged files, judged by a mark comgrasp wrote, never
by a file's name, columns or header (a user's table may have ours; a user's annotated copy of
our table has them and more):

- trials, replay and ablation tables (``.parquet``/``.csv``) and grasps files (``.json``): the
  sidecar ``.<name>.comgrasp-owner.json`` written beside them with their sha256
  (:func:`comgrasp.owner_mark.mark_file`); a file whose bytes changed since is not ours.
- rerun recordings (``.rrd``): the application id ``comgrasp`` in the recording's first
  message (its store info), which rerun writes uncompressed after the file header.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Final

from comgrasp.owner_mark import file_mark_problem

#: Suffixes of the single files that carry a sidecar mark.
SIDECAR_SUFFIXES: Final = (".parquet", ".csv", ".json")
#: Rerun's ``.rrd`` magic and the application id our views are recorded under.
_RRD_MAGIC: Final = b"RRF"
_RRD_APP: Final = b"comgrasp"


def _rrd_reason(path: Path) -> str | None:
    with path.open("rb") as f:
        head = f.read(4096)
    # file header: magic (4), version (4), options (4); then messages: kind u64, length u64
    if not head.startswith(_RRD_MAGIC) or len(head) < 28:
        return "it is not a rerun recording"
    (length,) = struct.unpack_from("<Q", head, 20)
    store_info = head[28 : 28 + min(length, len(head) - 28)]
    # protobuf: field 1 (string) of the application id, length-prefixed
    if b"\n" + bytes([len(_RRD_APP)]) + _RRD_APP in store_info:
        return None
    return "it is a rerun recording of another application"


def not_ours(path: Path) -> str | None:
    """Why the existing file ``path`` is not an unchanged output of comgrasp, or None."""
    if path.is_symlink():
        return "it is a symbolic link"
    if not path.is_file():
        return "it is not a regular file"
    suffix = path.suffix.lower()
    try:
        if suffix == ".rrd":
            return _rrd_reason(path)
        if suffix in SIDECAR_SUFFIXES:
            return file_mark_problem(path)
    except OSError as err:
        return f"it cannot be read ({err.strerror or err})"
    return f"comgrasp writes no {path.suffix or 'suffix-less'} file"


__all__ = ["SIDECAR_SUFFIXES", "not_ours"]
