"""Re-run chosen mutmut mutants against newer tests, in one process (issue 15).

mutmut's generated ``mutants/`` tree routes every mutated function through a trampoline that reads
``MUTANT_UNDER_TEST`` at call time, so one Python process can run a few test files once per mutant
(no fork and no torch import per mutant). Used for the survivors of a mutmut run, against tests
written while it ran, and as a fast first pass over mutants mutmut had not reached: a kill here
is a kill (the same tests pass with no mutant active); a survivor here is only a candidate, to be
run by mutmut itself against every test that covers it. Results in benchmarks/results/mutation.md.

    python benchmarks/mutation_recheck.py COPY_OF_MUTANTS_DIR names.txt tests.json out.json \
        [--timeout SECONDS] [--sample N --seed S]

``tests.json`` maps a mutant-name prefix to pytest arguments (the longest matching prefix wins),
or to a list of such argument lists: stages, run in order until one fails (a fast exact test file
first, so most mutants cost one short collection, not that of every file); the tests are first
run with no mutant active and must pass. ``--timeout``: a mutant whose tests run longer (an
endless loop: value iteration's 200 000 sweeps, a Dijkstra that never pops the goal) is stopped by
SIGALRM inside the test and counted as ``timeout`` (killed, as mutmut counts it).
``--sample N --seed S``: only a random N of the names (``random.Random(S).sample``), run in that
random order, for a run that cannot finish (stopped early, it has run a random sample). Each
verdict is also appended to ``out.json`` + ``l`` as it comes, so an interrupted run keeps what it decided;
``--resume`` then skips the names that file already has a verdict for (but ``timeout``, run again),
so the same command continues a stopped sample in the same order.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import time

import pytest


class MutantTimeout(Exception):
    """Raised by SIGALRM inside a test: the mutant ran past ``--timeout``."""


def _alarm(signum: int, frame: object) -> None:
    raise MutantTimeout


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("root")
    ap.add_argument("names_file")
    ap.add_argument("map_file")
    ap.add_argument("out_file")
    ap.add_argument("--timeout", type=int, default=0, help="seconds per mutant (0: none)")
    ap.add_argument("--sample", type=int, default=0, help="run only a random N of the names (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true", help="skip the names out.json + l already decided")
    args = ap.parse_args()
    root, out_file = args.root, os.path.abspath(args.out_file)  # before the chdir into root
    names = [line.strip() for line in open(args.names_file) if line.strip()]
    if args.sample:  # in random order too, so that a run stopped early has run a random sample
        names = random.Random(args.seed).sample(names, min(args.sample, len(names)))
    if args.resume and os.path.exists(out_file + "l"):
        with open(out_file + "l") as f:
            decided = {r["name"] for r in map(json.loads, filter(str.strip, f)) if r["verdict"] != "timeout"}
        names = [n for n in names if n not in decided]
    # every value as a list of stages, each a list of pytest arguments
    mapping = {k: v if v and isinstance(v[0], list) else [v] for k, v in json.load(open(args.map_file)).items()}
    os.chdir(root)
    sys.path.insert(0, root)
    common = ["-x", "-q", "-p", "no:warnings", "-p", "no:cacheprovider"]
    os.environ["MUTANT_UNDER_TEST"] = ""
    for test_args in sorted({tuple(stage) for v in mapping.values() for stage in v}):
        if pytest.main([*test_args, *common]) != 0:
            print(f"error: the tests {test_args} fail with no mutant active", file=sys.stderr)
            return 2
    signal.signal(signal.SIGALRM, _alarm)
    out = {}
    log = open(out_file + "l", "a")
    for name in names:
        best = max((k for k in mapping if name.startswith(k)), key=len, default=None)
        if best is None:
            out[name] = "no tests listed"
            continue
        os.environ["MUTANT_UNDER_TEST"] = name
        t0 = time.monotonic()
        signal.alarm(args.timeout)
        try:
            for stage in mapping[best]:
                rc = int(pytest.main([*stage, *common]))
                if rc != 0:
                    break
        except MutantTimeout:  # raised outside a test (collection, teardown): still past the limit
            rc = -1
        finally:
            signal.alarm(0)
            os.environ["MUTANT_UNDER_TEST"] = ""
        seconds = time.monotonic() - t0
        timed_out = args.timeout and seconds >= args.timeout
        out[name] = "timeout" if timed_out else {0: "survived", 1: "killed"}.get(rc, f"rc={rc}")
        print("RESULT", name, out[name], f"{seconds:.1f}s", flush=True)
        log.write(json.dumps({"name": name, "verdict": out[name], "seconds": round(seconds, 2)}) + "\n")
        log.flush()
    with open(out_file, "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
