"""``comgrasp doctor``: check every file of a session (CRCs included) and recover what can be saved.

Checking scans every record of every trial file (:mod:`comgrasp.analysis.mcap_scan`) and
compares the files with ``metadata.yaml``. Recovery writes a new session directory holding a
re-indexed copy of every salvageable message of every file (schemas, channels, metadata and
attachments kept), a ``metadata.yaml`` listing them, and a report of what could not be saved.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml
from mcap.writer import CompressionType, Writer

from comgrasp import wellknown as wk
from comgrasp.analysis import mcap_scan
from comgrasp.analysis.mcap_scan import ScanResult
from comgrasp.analysis.session import _TRIAL_FILE, METADATA_FILE, TrialFile, _row_from_messages
from comgrasp.errors import SessionError

REPORT_FILE: Final = "doctor_report.json"
_COMPRESSION: Final = {
    "": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}


@dataclass
class FileCheck:
    """The verdict on one trial file."""

    path: Path
    size_bytes: int
    ok: bool
    indexed: bool
    messages: int
    chunks: int
    problems: list[str] = field(default_factory=list)
    lost: str = ""
    recovered_to: Path | None = None
    recovered_messages: int = 0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready view for reports."""
        return {
            "file": self.path.name,
            "size_bytes": self.size_bytes,
            "ok": self.ok,
            "indexed": self.indexed,
            "messages": self.messages,
            "chunks": self.chunks,
            "problems": self.problems,
            "lost": self.lost,
            "recovered_to": self.recovered_to.name if self.recovered_to else None,
            "recovered_messages": self.recovered_messages,
        }


@dataclass
class DoctorReport:
    """What ``doctor`` found in a session (and, with recovery, what it saved)."""

    path: Path
    files: list[FileCheck] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    recovered: Path | None = None

    @property
    def ok(self) -> bool:
        """True when every file passed every check and metadata.yaml agrees with them."""
        return not self.problems and all(f.ok for f in self.files)

    def all_problems(self) -> list[str]:
        """Session-level problems then each file's, one line each."""
        lines = list(self.problems)
        for f in self.files:
            lines.extend(f.problems)
        return lines

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready view (also written as the recovery report)."""
        return {
            "session": self.path.name,
            "ok": self.ok,
            "problems": self.problems,
            "files": [f.as_dict() for f in self.files],
            "recovered": str(self.recovered.name) if self.recovered else None,
        }


def _session_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise SessionError("no such session directory or trial file", path=path)
    files = sorted(p for p in path.iterdir() if p.is_file() and _TRIAL_FILE.match(p.name))
    if not files:
        raise SessionError("no trial files (trial_NNNNNN.mcap)", path=path)
    return files


def _listed(path: Path) -> tuple[dict[str, int] | None, list[str]]:
    """Message count of each file metadata.yaml lists (None without one), and problems."""
    meta = path / METADATA_FILE
    if not meta.is_file():
        return None, [f"{path}: no {METADATA_FILE}"]
    try:
        info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        counts = {str(p): -1 for p in info.get("relative_file_paths") or []}
        for f in info.get("files") or []:
            counts[str(f["path"])] = int(f.get("message_count", -1))
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        return None, [f"{meta}: unreadable ({type(err).__name__})"]
    return counts, []


def _check_scan(path: Path, scan: ScanResult) -> FileCheck:
    problems = scan.problems()
    if path.name.endswith(".partial"):
        problems.insert(0, f"{path}: unfinished trial file (.partial)")
    ours = scan.library.startswith("comgrasp")  # valid MCAP may lack a summary; ours never do
    if ours and scan.complete and not scan.summary_chunk_indexes and scan.chunks:
        problems.append(f"{path}: no chunk indexes in the summary (unindexed file)")
    lost = "; ".join(lost.describe() for _, _, lost in scan.skipped)
    if scan.lost is not None:
        lost = "; ".join(x for x in (lost, scan.lost.describe()) if x)
    return FileCheck(
        path=path,
        size_bytes=scan.file_size,
        ok=not problems,
        indexed=bool(scan.summary_chunk_indexes) or (scan.complete and not scan.chunks),
        messages=scan.message_total,
        chunks=len(scan.chunks),
        problems=problems,
        lost=lost,
    )


def check_session(
    path: str | Path, *, progress: Callable[[Path], None] | None = None
) -> DoctorReport:
    """Check every trial file of a session (all records, CRCs included) against metadata.yaml."""
    return _run(Path(path), out=None, progress=progress)


def recover_session(
    path: str | Path, out: str | Path, *, progress: Callable[[Path], None] | None = None
) -> DoctorReport:
    """Check a session and write a repaired, indexed copy of what can be saved into ``out``."""
    target = Path(out)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise SessionError("recovery target exists and is not empty", path=target)
    return _run(Path(path), out=target, progress=progress)


def _run(path: Path, *, out: Path | None, progress: Callable[[Path], None] | None) -> DoctorReport:
    report = DoctorReport(path=path)
    files = _session_files(path)
    listed: dict[str, int] | None = None
    if path.is_dir():
        listed, report.problems = _listed(path)
    names = {p.name for p in files}
    if listed is not None:
        for name in listed:
            if name not in names:
                report.problems.append(f"{path / name}: listed in {METADATA_FILE} but missing")
    recovered: list[tuple[Path, ScanResult]] = []
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    for file in files:
        if progress is not None:
            progress(file)
        scan = mcap_scan.scan_file(file, resync=True)
        check = _check_scan(file, scan)
        if listed is not None and not file.name.endswith(".partial"):
            if file.name not in listed:
                check.problems.append(f"{file}: not listed in {METADATA_FILE}")
                check.ok = False
            elif listed[file.name] >= 0 and scan.ok and listed[file.name] != scan.message_total:
                check.problems.append(
                    f"{file}: {METADATA_FILE} counts {listed[file.name]} messages, "
                    f"the file holds {scan.message_total}"
                )
                check.ok = False
        report.files.append(check)
        if out is not None:
            written = _recover_file(file, scan, check, out)
            if written is not None:
                recovered.append((written, scan))
    if out is not None:
        _write_index(path, out, recovered)
        report.recovered = out
        (out / REPORT_FILE).write_text(
            json.dumps(report.as_dict(), indent=2, sort_keys=True) + "\n", encoding="utf-8"
        )
    return report


def _recover_file(file: Path, scan: ScanResult, check: FileCheck, out: Path) -> Path | None:
    """Write the salvageable part of one file, re-indexed; None when nothing can be saved."""
    name = file.name.removesuffix(".partial")
    target = out / name
    if target.exists():
        check.problems.append(f"{file}: a finished {name} exists too; the salvaged copy is skipped")
        return None
    if not scan.messages and not scan.metadata:
        check.problems.append(f"{file}: nothing salvageable")
        return None
    if scan.ok and check.indexed:
        target.write_bytes(file.read_bytes())
        check.recovered_to = target
        check.recovered_messages = scan.message_total
        return target
    trial_record = _salvaged_trial_record(file, scan, check)
    compression = scan.chunks[0].compression if scan.chunks else "lz4"
    with target.open("wb") as stream:
        writer = Writer(
            stream,
            chunk_size=4 * 1024 * 1024,
            compression=_COMPRESSION.get(compression, CompressionType.LZ4),
            enable_data_crcs=True,  # so a later doctor sees flips outside chunks too
        )
        writer.start(profile=scan.profile or wk.PROFILE, library=scan.library or "comgrasp doctor")
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data)
            for sid, s in scan.schemas.items()
        }
        channel_ids = {
            cid: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            for cid, c in scan.channels.items()
        }
        for m in scan.messages:
            writer.add_message(
                channel_ids[m.channel_id], m.log_time_ns, m.data, m.publish_time_ns, m.sequence
            )
        for att in scan.attachments:
            writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
        for meta in scan.metadata:
            if meta.name != wk.METADATA_TRIAL or trial_record is None:
                writer.add_metadata(meta.name, dict(meta.metadata))
        if trial_record is not None:
            writer.add_metadata(wk.METADATA_TRIAL, trial_record)
        writer.finish()  # type: ignore[no-untyped-call]
    check.recovered_to = target
    check.recovered_messages = len(scan.messages)
    return target


def _salvaged_trial_record(file: Path, scan: ScanResult, check: FileCheck) -> dict[str, str] | None:
    """A ``comgrasp.trial`` record for a file that lost its own (status ``salvaged``)."""
    if any(m.name == wk.METADATA_TRIAL for m in scan.metadata):
        return None
    from comgrasp.recorder.fingerprint import metadata_map

    row = _row_from_messages(TrialFile(file))
    match = _TRIAL_FILE.match(file.name)
    if row.get("trial") is None and match:
        row["trial"] = int(match.group(1))
    row["status"] = "salvaged"
    row["detail"] = f"recovered by doctor; lost: {check.lost or 'nothing known'}"
    row["file"] = file.name.removesuffix(".partial")
    return metadata_map(row)


def _write_index(source: Path, out: Path, recovered: list[tuple[Path, ScanResult]]) -> None:
    """metadata.yaml of the recovered session (custom data kept from the source)."""
    from comgrasp.recorder.metadata_yaml import FileInfo, SessionIndex, offered_qos

    index = SessionIndex()
    meta = source / METADATA_FILE
    if source.is_dir() and meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            index.custom_data = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        except (OSError, yaml.YAMLError, KeyError, TypeError):
            pass
    for target, _ in sorted(recovered, key=lambda item: item[0].name):
        scan = mcap_scan.scan_file(target)
        stamps = [m.log_time_ns for m in scan.messages]
        start = min(stamps, default=0)
        counts: dict[str, tuple[str, str, int]] = {}
        for m in scan.messages:
            channel = scan.channels[m.channel_id]
            schema = scan.schemas.get(channel.schema_id)
            qos = channel.metadata.get("offered_qos_profiles", offered_qos(channel.topic, False))
            typename, _, n = counts.get(channel.topic, (schema.name if schema else "", qos, 0))
            counts[channel.topic] = (typename, qos, n + 1)
        index.add_file(
            FileInfo(
                path=target.name,
                starting_time_ns=start,
                duration_ns=max(stamps, default=0) - start,
                message_count=len(stamps),
            ),
            counts,
        )
    (out / METADATA_FILE).write_text(index.render(), encoding="utf-8")


__all__ = ["REPORT_FILE", "DoctorReport", "FileCheck", "check_session", "recover_session"]
