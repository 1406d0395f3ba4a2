"""How fast the ``comgrasp`` command answers: help, version and two refused invocations.

Each is run as a fresh subprocess, the way a user types it: ``comgrasp --help``,
``comgrasp --version``, a refused option value (``record --trials -3``) and a missing input
path (``summary NOPATH``). The baseline is ``python -c pass`` with the same interpreter; all
five (and ``python -c "import typer"``, the floor under any typer command) are run in
interleaved rounds after one warm-up each, so a busy machine slows them alike. Figures are
medians of the wall time; ratio = median / median of ``python -c pass``. Targets: help and
version under 0.3 s, refused invocations under 0.5 s. The CPU time of each run (user +
system) is given beside it: on a machine shared with other work it is close to what the
wall time would be on an idle one.

Whether Python may cache compiled bytecode changes every figure (without a cache each run
compiles typer, rich and comgrasp anew): the run says which it had.

    .venv/bin/python bench/cli_startup.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGETS_S = {"help": 0.3, "version": 0.3, "bad_option": 0.5, "missing_path": 0.5}


def comgrasp_command() -> list[str]:
    """The installed console script beside this interpreter, else the package's ``-m``."""
    script = Path(sys.executable).with_name("comgrasp")
    return [str(script)] if script.exists() else [sys.executable, "-m", "comgrasp.cli"]


def invocations(tmp: Path) -> dict[str, tuple[list[str], bool]]:
    """name -> (argv, whether it must succeed)."""
    cg = comgrasp_command()
    return {
        "baseline": ([sys.executable, "-c", "pass"], True),
        "typer_import": ([sys.executable, "-c", "import typer"], True),
        "help": ([*cg, "--help"], True),
        "version": ([*cg, "--version"], True),
        "bad_option": ([*cg, "record", "--trials", "-3", "--out", str(tmp / "never")], False),
        "missing_path": ([*cg, "summary", str(tmp / "no-such-session")], False),
    }


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(argv: list[str], must_succeed: bool) -> tuple[float, float]:
    """(wall, CPU) seconds of one run; SystemExit when it does not end as it should."""
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, check=False)
    elapsed, cpu = time.perf_counter() - t0, _children_cpu_s() - cpu0
    if (done.returncode == 0) != must_succeed:
        raise SystemExit(f"{' '.join(argv)}: exit {done.returncode}\n{done.stderr}")
    return elapsed, cpu


def main() -> None:
    """Run the benchmark and print the JSON summary as the last line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5 rounds instead of 15 (< 30 s)")
    args = parser.parse_args()
    rounds = 5 if args.quick else 15
    with tempfile.TemporaryDirectory(prefix="comgrasp-bench-") as tmp:
        runs = invocations(Path(tmp))
        for argv, ok in runs.values():  # warm-up: caches, and a bytecode cache where allowed
            run_once(argv, ok)
        times: dict[str, list[float]] = {name: [] for name in runs}
        cpu: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(rounds):
            for name, (argv, ok) in runs.items():
                wall, used = run_once(argv, ok)
                times[name].append(wall)
                cpu[name].append(used)
        if (Path(tmp) / "never").exists():
            raise SystemExit("record --trials -3 created its --out: a refusal must leave nothing")
    medians = {name: statistics.median(values) for name, values in times.items()}
    cpu_medians = {name: statistics.median(values) for name, values in cpu.items()}
    base = medians["baseline"]
    cached = not (sys.dont_write_bytecode or os.environ.get("PYTHONDONTWRITEBYTECODE"))
    print(f"command: {' '.join(comgrasp_command())}; {rounds} rounds, medians")
    print(
        "bytecode cache: "
        + ("written" if cached else "not written (PYTHONDONTWRITEBYTECODE): modules without a .pyc")
        + ("" if cached else " are compiled on every run")
    )
    labels = {
        "baseline": "python -c pass (baseline)",
        "typer_import": "python -c 'import typer'",
        "help": "comgrasp --help",
        "version": "comgrasp --version",
        "bad_option": "comgrasp record --trials -3",
        "missing_path": "comgrasp summary NOPATH",
    }
    print(f"{'':34}{'wall':>6}{'CPU':>10}")
    for name, label in labels.items():
        line = f"{label + ':':<34}{medians[name] * 1e3:6.0f} ms{cpu_medians[name] * 1e3:7.0f} ms"
        if name in TARGETS_S:
            verdict = "ok" if medians[name] < TARGETS_S[name] else "over"
            line += f"  ({medians[name] / base:4.1f}x baseline; target < {TARGETS_S[name]} s: "
            line += f"{verdict})"
        print(line)
    result = {
        "bench": "cli_startup",
        "ratios": {name: round(medians[name] / base, 2) for name in TARGETS_S},
        "medians_s": {name: round(medians[name], 4) for name in TARGETS_S},
        "cpu_medians_s": {name: round(cpu_medians[name], 4) for name in TARGETS_S},
        "targets_s": TARGETS_S,
        "baseline_s": round(base, 4),
        "typer_import_s": round(medians["typer_import"], 4),
        "bytecode_cache": cached,
        "rounds": rounds,
        "quick": args.quick,
    }
    print(json.dumps(result, sort_keys=True))


if __name__ == "__main__":
    main()
