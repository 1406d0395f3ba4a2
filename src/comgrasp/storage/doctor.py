"""``comgrasp doctor``: check every file of a session (CRCs included) and recover what can be saved.

Checking scans every record of every trial file (:mod:`comgrasp.storage.mcap_scan`) and
compares the files with ``metadata.yaml`` and ``trials.jsonl``. Recovery writes a new session
directory holding a re-indexed copy of every salvageable message of every file (schemas,
channels, metadata and attachments kept), a ``metadata.yaml`` listing them, a report of what
could not be saved, and the session mark (the source's fingerprint), so that the copy is a
session comgrasp wrote. The recovered session is made exclusively and locked while written
(:mod:`~comgrasp.storage.session_lock`); the source is only read. A trial-named symbolic link
or a file this process may not read is reported in one line, never read nor copied. Files are
read in bounded pieces and messages are never held: the check counts them, recovery scans a
damaged file again and writes each verified chunk's messages as it goes; a file over a size
limit is a problem naming the file and the limit.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml
from mcap.records import Metadata

from comgrasp import safe_yaml
from comgrasp import wellknown as wk
from comgrasp.checksum import crc_problem
from comgrasp.errors import NO_SESSION, SessionError
from comgrasp.storage import layout
from comgrasp.storage.fingerprint import fingerprint_parts, metadata_map
from comgrasp.storage.layout import METADATA_FILE, REPORT_FILE
from comgrasp.storage.mcap_records import RawMessage
from comgrasp.storage.mcap_scan import ScanResult, read_attachment
from comgrasp.storage.mcap_writer import COMPRESSION, McapWriter
from comgrasp.storage.metadata_yaml import (
    CUSTOM_FINGERPRINT,
    SessionIndex,
    custom_data,
    listing_of_scan,
    load_metadata,
)
from comgrasp.storage.session_lock import SessionLock, holds_entries, make_directory
from comgrasp.storage.trial_file import TrialFile, open_source, scan_file
from comgrasp.storage.trial_index import UNREADABLE, iter_lines, line_limit_problem, parse_line
from comgrasp.storage.trial_record import row_from_messages
from comgrasp.wording import counted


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


def _session_files(path: Path) -> tuple[list[Path], list[Path]]:
    """The trial files to check, and the trial-named links (refused: never read)."""
    if path.is_file():
        return [path], []
    if not path.is_dir():
        raise SessionError(NO_SESSION, path=path)
    files, links = layout.scan_trial_files(path)
    if not files:
        why = f" it may read ({layout.refusal(links[0])})" if links else ""
        raise SessionError(f"no trial files (trial_NNNNNN.mcap){why}", path=path)
    return files, links


@dataclass
class _Listing:
    """What metadata.yaml says about the files and topics (checked against the files)."""

    counts: dict[str, int]
    topics: dict[str, tuple[str, int]]  # topic -> (type name, message count)
    total: int | None


def _listed(path: Path) -> tuple[_Listing | None, list[str]]:
    """What metadata.yaml lists (None without one or unreadable), and problems."""
    meta = path / METADATA_FILE
    if not meta.is_file():
        return None, [f"{path}: no {METADATA_FILE}"]
    try:
        info = load_metadata(meta)["rosbag2_bagfile_information"]
        counts = {str(p): -1 for p in info.get("relative_file_paths") or []}
        for f in info.get("files") or []:
            counts[str(f["path"])] = int(f.get("message_count", -1))
        topics: dict[str, tuple[str, int]] = {}
        for t in info.get("topics_with_message_count") or []:
            topic = t["topic_metadata"]
            topics[str(topic["name"])] = (str(topic["type"]), int(t["message_count"]))
        total = info.get("message_count")
        listing = _Listing(counts, topics, None if total is None else int(total))
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as err:
        return None, [f"{meta}: unreadable ({type(err).__name__}: {err})".splitlines()[0]]
    return listing, []


def _check_listing(path: Path, listing: _Listing, scans: dict[str, ScanResult]) -> list[str]:
    """metadata.yaml against the files: each topic's type and count, the total.

    rosbag2 readers trust these (a wrong type name makes them drop a topic silently).
    """
    meta = path / METADATA_FILE
    problems: list[str] = []
    types: dict[str, set[str]] = {}
    counts: dict[str, int] = {}
    complete = all(scan.ok for scan in scans.values()) and set(scans) >= set(listing.counts)
    for scan in scans.values():
        for channel in scan.channels.values():
            schema = scan.schemas.get(channel.schema_id)
            types.setdefault(channel.topic, set()).add(schema.name if schema else "")
        for topic, n in scan.message_counts().items():
            counts[topic] = counts.get(topic, 0) + n
    for topic, (typename, n) in sorted(listing.topics.items()):
        found = types.get(topic)
        if found is None:
            if complete:
                problems.append(f"{meta}: lists topic {topic} that no file holds")
            continue
        if found != {typename}:
            problems.append(
                f"{meta}: topic {topic} listed as {typename}, the files hold "
                f"{', '.join(sorted(found))}"
            )
        if complete and counts.get(topic, 0) != n:
            problems.append(
                f"{meta}: topic {topic} listed with {counted(n, 'message')}, the files hold "
                f"{counts.get(topic, 0)}"
            )
    for topic in sorted(set(types) - set(listing.topics)):
        problems.append(f"{meta}: topic {topic} of the files is not listed")
    total = sum(counts.values())
    if complete and listing.total is not None and listing.total != total:
        problems.append(
            f"{meta}: lists {counted(listing.total, 'message')}, the files hold {total}"
        )
    return problems


def _rebuilt_index(scans: dict[str, ScanResult]) -> dict[str, Any]:
    """metadata.yaml as the recorder writes it for these (intact) files, parsed."""
    index = SessionIndex()
    for name in sorted(scans):
        index.add_file(*listing_of_scan(name, scans[name]))
    doc: dict[str, Any] = safe_yaml.loads(index.render())["rosbag2_bagfile_information"]
    return doc


def _comparable(info: dict[str, Any]) -> dict[str, Any]:
    """A bag information block with its topic list keyed by name (order carries nothing)."""
    out = {k: v for k, v in info.items() if k != "custom_data"}
    topics = out.get("topics_with_message_count") or []
    out["topics_with_message_count"] = {
        str(t["topic_metadata"]["name"]): t for t in topics if isinstance(t, dict)
    }
    return out


def _check_rebuilt(path: Path, scans: dict[str, ScanResult]) -> list[str]:
    """Every field of metadata.yaml against what the files say (intact sessions only).

    Times, counts, QoS and types feed rosbag2 readers; the custom data (format, software,
    session name, fingerprint) must match the session records of the last trial file.
    """
    meta = path / METADATA_FILE
    if not scans or not all(scan.ok for scan in scans.values()):
        return []  # damage is reported per file; the listing cannot be rebuilt
    try:
        stored = load_metadata(meta)["rosbag2_bagfile_information"]
        if not isinstance(stored, dict):
            raise TypeError
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return []  # reported by _listed
    problems = []
    expected = _comparable(_rebuilt_index(scans))
    have = _comparable(stored)
    for key in sorted(set(expected) | set(have)):
        if key == "topics_with_message_count":
            for topic in sorted(set(expected[key]) | set(have.get(key, {}))):
                if expected[key].get(topic) != have.get(key, {}).get(topic):
                    problems.append(f"{meta}: entry of topic {topic} disagrees with the files")
        elif expected.get(key) != have.get(key):
            problems.append(f"{meta}: {key} disagrees with the files")
    problems.extend(_check_custom_data(meta, stored.get("custom_data"), scans))
    return problems


def _check_custom_data(meta: Path, custom: Any, scans: dict[str, ScanResult]) -> list[str]:
    if not isinstance(custom, dict) or CUSTOM_FINGERPRINT not in custom:
        return []  # not written by our recorder (imported elsewhere)
    last = scans[max(scans)]
    records = {}
    for m in last.metadata:
        if crc_problem(m.metadata) is None and "json" in m.metadata:
            records[m.name] = json.loads(m.metadata["json"])
    session = records.get(wk.METADATA_SESSION, {})
    digests = None
    if all(name in records for name in (wk.METADATA_CONFIG, wk.METADATA_CALIBRATION)):
        digests = fingerprint_parts(
            object_info=records.get(wk.METADATA_OBJECT, {}),
            calibration=records[wk.METADATA_CALIBRATION],
            config=records[wk.METADATA_CONFIG],
        )
    expected = custom_data(
        format_version=session.get("format_version"),
        software_version=session.get("software_version"),
        session=session.get("session"),
        fingerprint=session.get("fingerprint"),
        digests=digests,
    )
    return [
        f"{meta}: custom_data {key} disagrees with the session records"
        for key, value in expected.items()
        if value is not None and str(custom.get(key)) != str(value)
    ]


def _check_trial_index(path: Path, scans: dict[str, ScanResult]) -> list[str]:
    """trials.jsonl against the files: each line's CRC, size and trial record, read a line at
    a time (a line over the limit is a problem, never read whole)."""
    index = path / layout.TRIAL_INDEX_FILE
    if not index.is_file():
        return []
    problems: list[str] = []
    try:
        for number, raw, whole, size in iter_lines(index):
            if raw is None:
                problems.append(line_limit_problem(index, number, size))
            elif raw:
                problems.extend(_check_index_line(f"{index}: line {number}", raw, whole, scans))
    except OSError as err:
        problems.append(f"{index}: unreadable ({err.strerror})")
    return problems


def _check_index_line(
    where: str, raw: bytes, whole: bool, scans: dict[str, ScanResult]
) -> list[str]:
    """One line of trials.jsonl against the file it names."""
    try:
        entry, problem = parse_line(raw)
    except UNREADABLE as err:
        if not whole:  # a crash mid-append tears only the last line; a resume ends it
            return [f"{where}: torn last line (cut by a crash mid-append)"]
        return [f"{where}: unreadable ({type(err).__name__})"]
    if problem is not None:
        return [f"{where}: {problem}"]
    name, size, record = entry.file, entry.size, entry.record
    scan = scans.get(name)
    if scan is None:
        return []  # a missing file is reported against metadata.yaml
    problems = []
    if size != scan.file_size:
        problems.append(f"{where}: says {name} holds {size} bytes, it holds {scan.file_size}")
    own = next((m for m in scan.metadata if m.name == wk.METADATA_TRIAL), None)
    if own is not None and own.metadata.get("json") != record:
        problems.append(f"{where}: trial record differs from the one in {name}")
    return problems


def _record_problems(path: Path, scan: ScanResult) -> list[str]:
    """Metadata records whose own CRC fails (MCAP checks no byte of a metadata record)."""
    problems = []
    for record in scan.metadata:
        problem = crc_problem(record.metadata)
        if problem is not None:
            problems.append(f"{path}: metadata record {record.name}: {problem}")
    return problems


def _trimmed(scan: ScanResult) -> ScanResult:
    """What the checks after a file's own need of its scan (channels, counts, its trial
    record): checking many files holds one file's records at a time, not every file's."""
    trial = [m for m in scan.metadata if m.name == wk.METADATA_TRIAL][:1]
    return replace(
        scan, metadata=trial, attachments=[], chunks=[], summary_chunk_indexes=[], messages=[]
    )


def _check_scan(path: Path, scan: ScanResult) -> FileCheck:
    problems = scan.problems()
    if layout.is_partial(path.name):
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
    """Check a session and write a repaired, indexed copy of what can be saved into ``out``.

    ``out`` is made exclusively (or must be empty) and stays locked while it is written, so
    two recoveries, or a recorder, never write into it at once.
    """
    target = Path(out)
    if (target.exists() or target.is_symlink()) and (not target.is_dir() or holds_entries(target)):
        raise SessionError("recovery target exists and is not empty", path=target)
    make_directory(target)
    with SessionLock.acquire(target):
        if holds_entries(target):  # judged again under the lock: written meanwhile
            raise SessionError("recovery target exists and is not empty", path=target)
        return _run(Path(path), out=target, progress=progress)


def _run(path: Path, *, out: Path | None, progress: Callable[[Path], None] | None) -> DoctorReport:
    report = DoctorReport(path=path)
    files, links = _session_files(path)
    listing: _Listing | None = None
    if path.is_dir():
        listing, report.problems = _listed(path)
    report.problems.extend(layout.refusal(link) for link in links)
    listed = None if listing is None else listing.counts
    names = {p.name for p in [*files, *links]}  # a link is reported, not as missing
    scans: dict[str, ScanResult] = {}
    if listed is not None:
        for name in listed:
            if name not in names:
                report.problems.append(f"{path / name}: listed in {METADATA_FILE} but missing")
    recovered: list[tuple[Path, ScanResult]] = []
    unread = False
    for file in files:
        if progress is not None:
            progress(file)
        try:
            scan = scan_file(file, resync=True)
        except SessionError as err:  # unreadable (permission): named, never copied
            unreadable = FileCheck(
                path=file,
                size_bytes=0,
                ok=False,
                indexed=False,
                messages=0,
                chunks=0,
                problems=[f"{err}; not read"],
            )
            report.files.append(unreadable)
            unread = True
            continue
        check = _check_scan(file, scan)
        check.problems.extend(_record_problems(file, scan))
        check.ok = check.ok and not check.problems
        if not layout.is_partial(file.name):
            if scans:  # the later checks need all of the last file's records, of others less
                last = max(scans)
                scans[last] = _trimmed(scans[last])
            scans[file.name] = scan
        if listed is not None and not layout.is_partial(file.name):
            if file.name not in listed:
                check.problems.append(f"{file}: not listed in {METADATA_FILE}")
                check.ok = False
            elif listed[file.name] >= 0 and scan.ok and listed[file.name] != scan.message_total:
                check.problems.append(
                    f"{file}: {METADATA_FILE} counts {counted(listed[file.name], 'message')}, "
                    f"the file holds {scan.message_total}"
                )
                check.ok = False
        report.files.append(check)
        if out is not None:
            written = _recover_file(file, scan, check, out)
            if written is not None:
                recovered.append((written, _trimmed(scan)))
    if path.is_dir():
        if listing is not None:
            report.problems.extend(_check_listing(path, listing, scans))
            if not report.problems and not unread:  # the listing is rebuilt from every file
                report.problems.extend(_check_rebuilt(path, scans))
        report.problems.extend(_check_trial_index(path, scans))
    if out is not None:
        _write_index(path, out, recovered)
        report.recovered = out
        (out / REPORT_FILE).write_text(
            json.dumps(report.as_dict(), indent=2, sort_keys=True) + "\n", encoding="utf-8"
        )
    return report


def _recover_file(file: Path, scan: ScanResult, check: FileCheck, out: Path) -> Path | None:
    """Write the salvageable part of one file, re-indexed; None when nothing can be saved."""
    name = layout.finished_name(file.name)
    target = out / name
    if target.exists():
        check.problems.append(f"{file}: a finished {name} exists too; the salvaged copy is skipped")
        return None
    if not scan.message_total and not scan.metadata:
        check.problems.append(f"{file}: nothing salvageable")
        return None
    if scan.ok and check.indexed:
        shutil.copyfile(file, target)  # copied in pieces, never read whole
        check.recovered_to = target
        check.recovered_messages = scan.message_total
        return target
    kept_metadata = [m for m in scan.metadata if crc_problem(m.metadata) is None]
    trial_record = _salvaged_trial_record(file, scan, kept_metadata, check)
    compression = scan.chunks[0].compression if scan.chunks else "lz4"
    with target.open("wb") as stream:
        writer = McapWriter(
            stream,
            compression=compression if compression in COMPRESSION else "lz4",
            chunk_size=4 * 1024 * 1024,
            profile=scan.profile or wk.PROFILE,
            library=scan.library or "comgrasp doctor",
        )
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
        written = 0

        def write(batch: list[RawMessage]) -> None:
            """Each verified chunk's messages as the second scan reaches them (none held)."""
            nonlocal written
            for m in batch:
                cid = channel_ids.get(m.channel_id)
                if cid is not None:  # None only if the file changed since it was checked
                    writer.add_message(cid, m.log_time_ns, m.data, m.publish_time_ns, m.sequence)
                    written += 1

        scan_file(file, resync=True, sink=write)
        with open_source(file) as source:  # one at a time: the scan held none
            for ref in scan.attachments:
                try:
                    att = read_attachment(source, ref)
                except ValueError as err:
                    check.problems.append(f"{file}: offset {ref.offset}: {err}; not recovered")
                    continue
                writer.add_attachment(
                    att.create_time, att.log_time, att.name, att.media_type, att.data
                )
        for meta in kept_metadata:  # a record failing its CRC is left out (rebuilt below)
            if meta.name != wk.METADATA_TRIAL or trial_record is None:
                writer.add_metadata(meta.name, dict(meta.metadata))
        if trial_record is not None:
            writer.add_metadata(wk.METADATA_TRIAL, trial_record)
        writer.finish()
    check.recovered_to = target
    check.recovered_messages = written
    return target


def _salvaged_trial_record(
    file: Path, scan: ScanResult, kept: list[Metadata], check: FileCheck
) -> dict[str, str] | None:
    """A ``comgrasp.trial`` record for a file that lost its own (status ``salvaged``)."""
    if any(m.name == wk.METADATA_TRIAL for m in kept):
        return None
    row = row_from_messages(TrialFile(file))
    number = layout.trial_number(file.name)
    if row.get("trial") is None and number is not None:
        row["trial"] = number
    row["status"] = "salvaged"
    row["detail"] = f"recovered by doctor; lost: {check.lost or 'nothing known'}"
    row["file"] = layout.finished_name(file.name)
    return metadata_map(row)


def _write_index(source: Path, out: Path, recovered: list[tuple[Path, ScanResult]]) -> None:
    """metadata.yaml of the recovered session (custom data kept from the source)."""
    index = SessionIndex()
    meta = source / METADATA_FILE
    if source.is_dir() and meta.is_file():
        try:
            info = load_metadata(meta)["rosbag2_bagfile_information"]
            index.custom_data = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        except (OSError, yaml.YAMLError, KeyError, TypeError):
            pass
    for target, _ in sorted(recovered, key=lambda item: item[0].name):
        scan = scan_file(target)
        index.add_file(*listing_of_scan(target.name, scan, default_qos=True))
    (out / METADATA_FILE).write_text(index.render(), encoding="utf-8")
    from comgrasp.storage.ownership import write_session_mark  # ownership reads with doctor

    write_session_mark(out, index.custom_data.get(CUSTOM_FINGERPRINT, ""))


__all__ = ["REPORT_FILE", "DoctorReport", "FileCheck", "check_session", "recover_session"]
