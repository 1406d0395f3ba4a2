"""Fault injection: single changes to a session against every reading command, and their memory.

The oracle of tests/test_damage_oracle.py (tests/damage_oracle.py, shared): a small recorded
session (2 episodes, 5 trials), each reading command's intact output, then seeded single
changes of every file kind (bit flips and cuts of each trial file, metadata.yaml,
trials.jsonl and the ownership mark; each file deleted; extra files). Each command's result
is classified: identical, named-and-nonzero (a ``problem:`` line names the file and trial),
allowed-and-noted (``--allow-damaged`` gives the session without exactly those trials and
says so), or a failure: SILENT DIFFERENCE, traceback, hang, a refusal naming nothing. The
cheap commands run on every change, the costly ones (replay stability, ablate, report) on a
seeded subset per file kind. Then each command runs on a few damaged copies in a subprocess
of its own (``--allow-damaged``: the whole computation) and its peak RSS is read from
``resource.getrusage(RUSAGE_CHILDREN)`` in a wrapper process around it.

The figures are counts, not a ratio: the last line's ``ok`` is true when no run failed.
Full run: the test's 1,014 changes on two workers, the memory runs (3 damaged copies per
command) beside them. ``--quick``: 2 changes of each file kind on one worker, one damaged copy
per command beside it: about 38 s of CPU in two processes, so about 22 s on two idle cores.

    .venv/bin/python bench/faults.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the oracle is shared with the test

from damage_oracle import (  # noqa: E402
    API,
    COMMANDS,
    FAILURES,
    FLIP,
    TRUNCATE,
    Change,
    Command,
    costly_subset,
    draw_changes,
    mcap_records,
    record_session,
    run_oracle,
)

#: Changes per file kind each costly command runs on (the test's).
COSTLY_PER_KIND = {"replay stability": 10, "ablate": 6, "report": 2}
QUICK_COSTLY_PER_KIND = {"replay stability": 1, "ablate": 1, "report": 1}
#: Changes per file kind with --quick.
QUICK_PER_KIND = 2

#: Runs the command given after it and prints its exit code and peak RSS (KiB, Linux).
_WRAPPER = (
    "import json, resource, subprocess, sys\n"
    "done = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
    "peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
    "print(json.dumps({'rc': done.returncode, 'maxrss_kib': peak,"
    " 'traceback': 'Traceback (most recent' in done.stderr}))\n"
)
_API_SNIPPET = (
    "import sys\n"
    "from comgrasp.analysis import load_trials, summarize\n"
    "print(summarize(load_trials(sys.argv[1], allow_damaged=True)))\n"
)


def _memory_cases(pristine: dict[str, bytes], quick: bool) -> list[Change]:
    """Damaged copies the commands run on for their memory: a flipped byte in a cloud chunk
    (found by the replay), a trial file cut in half, metadata.yaml with a high bit flipped."""
    first = pristine["trial_000000.mcap"]
    chunks = [r for r in mcap_records(first) if first[r] == 0x06]
    cases = [
        Change(FLIP, "trial_000000.mcap", chunks[-1] + 200, 3),
        Change(TRUNCATE, "trial_000002.mcap", len(pristine["trial_000002.mcap"]) // 2),
        Change(FLIP, "metadata.yaml", 277, 7),
    ]
    return cases[:1] if quick else cases


def _argv(command: Command, session: Path, out: Path) -> list[str]:
    """The command line of one memory run (``--allow-damaged`` where the command has it)."""
    if command.name == API:
        return [sys.executable, "-c", _API_SNIPPET, str(session)]
    cli = [sys.executable, "-m", "comgrasp.cli"]
    return [*cli, *command.argv(session, out, allow=command.allows)]


@dataclass
class Memory:
    """One command's memory runs: the largest peak RSS, the exit codes, any traceback."""

    peak_rss_mib: float = 0.0
    exits: list[int] = field(default_factory=list)
    traceback: bool = False


def peak_rss(
    root: Path, source: Path, pristine: dict[str, bytes], quick: bool, threads: int
) -> dict[str, Memory]:
    """Per command: its runs on the damaged copies, each in a process of its own
    (``threads`` at a time)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "src"), env.get("PYTHONPATH")) if p)
    runs: list[tuple[str, list[str]]] = []
    for i, change in enumerate(_memory_cases(pristine, quick)):
        session = root / f"case{i}" / source.name
        shutil.copytree(source, session)
        change.apply(session, pristine)
        for command in COMMANDS:
            out = root / f"case{i}" / "out" / command.name.replace(" ", "_")
            out.mkdir(parents=True)
            runs.append((command.name, _argv(command, session, out)))

    def one(item: tuple[str, list[str]]) -> tuple[str, dict[str, Any]]:
        name, argv = item
        done = subprocess.run(
            [sys.executable, "-c", _WRAPPER, *argv],
            capture_output=True,
            text=True,
            env=env,
            check=True,
            timeout=600,
        )
        got: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
        return name, got

    result: dict[str, Memory] = {c.name: Memory() for c in COMMANDS}
    with ThreadPoolExecutor(threads) as pool:  # one process per run: each has its own peak
        for name, got in pool.map(one, runs):
            entry = result[name]
            entry.peak_rss_mib = max(entry.peak_rss_mib, round(got["maxrss_kib"] / 1024, 1))
            entry.exits.append(int(got["rc"]))
            entry.traceback = entry.traceback or bool(got["traceback"])
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 changes per file kind (< 30 s)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="comgrasp-bench-") as tmp:
        root = Path(tmp)
        source = record_session(root / "pristine" / "sess")
        pristine = {p.name: p.read_bytes() for p in sorted(source.iterdir()) if p.is_file()}
        changes = draw_changes(pristine)
        if args.quick:  # a seeded few of each file kind
            picked = costly_subset(changes, QUICK_PER_KIND, salt=1)
            changes = [c for c in changes if c in picked]
        costly = QUICK_COSTLY_PER_KIND if args.quick else COSTLY_PER_KIND
        workers = 1 if args.quick else min(2, os.cpu_count() or 1)
        t1 = time.perf_counter()
        with ThreadPoolExecutor(1) as background:  # the memory runs beside the oracle
            memory_run = background.submit(
                peak_rss, root / "memory", source, pristine, args.quick, 1
            )
            tally = run_oracle(root / "oracle", source, changes, costly, workers=workers)
            oracle_s = time.perf_counter() - t1
            memory = memory_run.result()
            both_s = time.perf_counter() - t1
    failures = {category: tally.count(category) for category in FAILURES}
    runs = sum(tally.runs.values())
    print(f"session: 5 trials in 2 episodes; {len(changes)} changes, {runs} command runs")
    print(
        f"oracle: {oracle_s:.1f} s on {workers} worker(s); with the memory runs beside it "
        f"(one process at a time): {both_s:.1f} s"
    )
    print(tally.table())
    for line in tally.baseline:
        print(f"intact session not clean: {line}")
    for verdict in tally.failures[:20]:
        print(f"FAILED {verdict.line()}")
    print(f"{'command':<18}{'runs':>6}{'peak RSS':>11}  exit codes (--allow-damaged)")
    for command in COMMANDS:
        entry = memory[command.name]
        print(
            f"{command.name:<18}{tally.runs_of(command.name):>6}"
            f"{entry.peak_rss_mib:>8.1f} MiB  {entry.exits}"
        )
    memory_ok = not any(entry.traceback for entry in memory.values())
    ok = not tally.failures and not tally.baseline and memory_ok
    record = {
        "bench": "faults",
        "ok": ok,
        "changes": len(changes),
        "runs": runs,
        "cases_per_file_kind": dict(sorted(tally.cases.items())),
        "silent_differences": failures["SILENT DIFFERENCE"],
        "tracebacks": failures["traceback"],
        "hangs": failures["hang"],
        "unnamed_refusals": failures["refused-unnamed"],
        "runs_by_category": {
            c: tally.count(c) for c in ("identical", "named-and-nonzero", "allowed-and-noted")
        },
        "peak_rss_mib": {name: entry.peak_rss_mib for name, entry in memory.items()},
        "memory_run_tracebacks": not memory_ok,
        "workers": workers,
        "wall_s": round(time.perf_counter() - t0, 1),
        "quick": bool(args.quick),
    }
    print(json.dumps(record, sort_keys=True))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
