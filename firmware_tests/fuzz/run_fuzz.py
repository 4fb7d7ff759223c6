"""Builds the libFuzzer harnesses of this folder against generated_c/ (both precisions, with
AddressSanitizer and UndefinedBehaviorSanitizer, every finding fatal) and runs each for a
bounded time or number of runs. Exit 0 when no harness crashed.

    python firmware_tests/fuzz/run_fuzz.py [--seconds S | --runs N] [--out DIR] [--harness NAME]
        [--precision double|float]

`make fuzz` runs it with --seconds 60; firmware_tests/test_fuzz.py with a few thousand runs.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
HARNESSES = ("controller", "command", "decode")
MAX_LEN = {"controller": 2048, "command": 1024, "decode": 300}


def compiler() -> str | None:
    return shutil.which("clang-14") or shutil.which("clang")


def build(harness: str, precision: str, out: Path) -> Path:
    cc = compiler()
    if cc is None:
        raise RuntimeError("clang (clang-14) with libFuzzer is needed (scripts/install-system-deps.sh)")
    src = REPO / "generated_c" / precision
    exe = out / f"fuzz_{harness}_{precision}"
    cmd = [cc, "-std=c99", "-O1", "-g", "-ffp-contract=off", "-fsanitize=fuzzer,address,undefined",
           "-fno-sanitize-recover=all", "-I", str(src), *map(str, sorted(src.glob("*.c"))),
           str(HERE / f"fuzz_{harness}.c"), "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def seed_corpus(harness: str, folder: Path) -> Path | None:
    """Valid messages of every type (tpmgen.protocol), so that mutations start past the CRC:
    MOVE, STOP, FLUSH, a move over the reference limits, a version 1 frame, another epoch."""
    if harness not in ("command", "decode"):
        return None
    from tpmgen import protocol as pr

    move = [pr.encode_move(i, (0.01 * (i + 1), 0.0, -0.62), 0.5, bool(i % 2)) for i in range(3)]
    v1 = bytearray(move[0])
    v1[2] = 1
    messages = [move[0], pr.encode_stop(0), pr.encode_flush(0), pr.encode_move(0, (0.1, 0.0, -0.62), 0.02, False),
                bytes(v1), pr.encode_move(0, (0.01, 0.0, -0.62), 0.5, False, epoch=7)]
    programs = [[move[0], move[1], pr.encode_stop(2)], [move[0], move[1], move[2], pr.encode_flush(3)],
                [move[0], pr.encode_stop(1), pr.encode_move(2, (0.0, 0.0, -0.62), 0.5, False)]]
    folder.mkdir(parents=True, exist_ok=True)
    if harness == "decode":   # flag byte (odd: repair the CRC), then the frame
        seeds = [bytes([flag]) + m for m in messages for flag in (0, 1)]
    else:                     # (length byte, message) pairs, submitted in turn
        seeds = [b"".join(bytes([len(m)]) + m for m in prog) for prog in [[m] for m in messages] + programs]
    for i, seed in enumerate(seeds):
        (folder / f"seed{i:02d}").write_bytes(seed)
    return folder


def run(exe: Path, harness: str, runs: int | None, seconds: int | None, workdir: Path) -> dict:
    args = [str(exe), f"-max_len={MAX_LEN[harness]}", "-seed=1", f"-artifact_prefix={workdir}/"]
    args.append(f"-runs={runs}" if runs is not None else f"-max_total_time={seconds}")
    corpus = seed_corpus(harness, workdir / f"corpus_{exe.name}")
    if corpus is not None:
        args.append(str(corpus))
    proc = subprocess.run(args, capture_output=True, text=True, cwd=workdir)
    done = re.findall(r"Done (\d+) runs", proc.stderr)
    return {"harness": exe.name, "returncode": proc.returncode, "runs": int(done[-1]) if done else None,
            "tail": proc.stderr.strip().splitlines()[-5:]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--seconds", type=int, default=None)
    g.add_argument("--runs", type=int, default=None)
    ap.add_argument("--out", default=None, help="folder for the builds and any crash artifacts")
    ap.add_argument("--harness", choices=HARNESSES, action="append", help="only this harness (repeatable)")
    ap.add_argument("--precision", choices=("double", "float"), action="append", help="only this precision")
    args = ap.parse_args(argv)
    seconds = args.seconds if args.runs is None and args.seconds is not None else (None if args.runs else 60)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="tpm-fuzz-"))
    out.mkdir(parents=True, exist_ok=True)
    failed = 0
    for precision in args.precision or ("double", "float"):
        for harness in args.harness or HARNESSES:
            res = run(build(harness, precision, out), harness, args.runs, seconds, out)
            print(f"{res['harness']}: {res['runs']} runs, exit {res['returncode']}")
            if res["returncode"] != 0:
                failed += 1
                print("\n".join(res["tail"]))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
