"""Re-run chosen mutmut mutants against newer tests, in one process (issue 15).

mutmut's generated ``mutants/`` tree routes every mutated function through a trampoline that reads
``MUTANT_UNDER_TEST`` at call time, so one Python process can run a few test files once per mutant
(no fork and no torch import per mutant). Used for the survivors of a mutmut run, against tests
written while it ran; results in benchmarks/results/mutation.md.

    python benchmarks/mutation_recheck.py COPY_OF_MUTANTS_DIR names.txt tests.json out.json

``tests.json`` maps a mutant-name prefix to pytest arguments (the longest matching prefix wins);
the tests are first run with no mutant active and must pass.
"""

from __future__ import annotations

import json
import os
import sys

import pytest


def main() -> int:
    root, names_file, map_file, out_file = sys.argv[1:5]
    names = [line.strip() for line in open(names_file) if line.strip()]
    mapping = json.load(open(map_file))
    os.chdir(root)
    sys.path.insert(0, root)
    common = ["-x", "-q", "-p", "no:warnings", "-p", "no:cacheprovider"]
    os.environ["MUTANT_UNDER_TEST"] = ""
    for args in sorted({tuple(v) for v in mapping.values()}):
        if pytest.main([*args, *common]) != 0:
            print(f"error: the tests {args} fail with no mutant active", file=sys.stderr)
            return 2
    out = {}
    for name in names:
        best = max((k for k in mapping if name.startswith(k)), key=len, default=None)
        if best is None:
            out[name] = "no tests listed"
            continue
        os.environ["MUTANT_UNDER_TEST"] = name
        rc = int(pytest.main([*mapping[best], *common]))
        os.environ["MUTANT_UNDER_TEST"] = ""
        out[name] = {0: "survived", 1: "killed"}.get(rc, f"rc={rc}")
        print("RESULT", name, out[name], flush=True)
    with open(out_file, "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
