"""Per-module mutation table from a mutmut 3 run (issue 15; results in benchmarks/results/mutation.md).

mutmut mutates a copy of the package under ``mutants/`` (``[tool.mutmut]`` in pyproject.toml) and
keeps each mutant's outcome there; this reads them back with ``mutmut results --all true`` and
counts them per module (or per function, for the modules only partly in scope), and with
``--survivors FILE`` writes every surviving mutant's diff (``mutmut show``) for review.

    cd DIR_WITH_MUTANTS && python benchmarks/mutation_score.py [--survivors survivors.txt]

"Equivalent" mutants cannot be told apart from the original by any test; they are listed by name
in ``--equivalent FILE`` (one name per line, ``# reason`` after it), decided by reading each diff.

``--previous DIR`` (an earlier run's directory, holding its own ``mutants/``) fills in mutants this
run did not check with that run's verdict, but only where the mutated function's source text is
the same in both trees (mutmut names mutants per function, so an unchanged function keeps its
mutants' names and diffs); ``--previous-recheck`` are that run's re-check results.
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

# (label, mutant-name pattern): the scope, in report order
SCOPE = [
    ("env/rules.py", r"^hopper_rl\.env\.rules\."),
    ("terrain/conversion.py", r"^hopper_rl\.terrain\.conversion\."),
    ("terrain/generators.py: perturb", r"^hopper_rl\.terrain\.generators\.x_perturb__"),
    ("oracle/__init__.py", r"^hopper_rl\.oracle\.x"),
    ("oracle/graph.py", r"^hopper_rl\.oracle\.graph\."),
    ("oracle/min_energy.py", r"^hopper_rl\.oracle\.min_energy\."),
    ("oracle/discounted.py", r"^hopper_rl\.oracle\.discounted\."),
    ("agents/loss.py", r"^hopper_rl\.agents\.loss\."),
    ("agents/replay.py", r"^hopper_rl\.agents\.replay\."),
    ("agents/learning.py", r"^hopper_rl\.agents\.learning\."),
    ("agents/networks.py", r"^hopper_rl\.agents\.networks\."),
    ("train/metrics.py", r"^hopper_rl\.train\.metrics\."),
    ("train/evaluation.py", r"^hopper_rl\.train\.evaluation\."),
    # the one training engine (issue 21)
    ("train/engine.py", r"^hopper_rl\.train\.engine\."),
    ("agents/group.py", r"^hopper_rl\.agents\.group\."),
    ("agents/batched.py", r"^hopper_rl\.agents\.batched\."),
    ("agents/segment_sampler.py", r"^hopper_rl\.agents\.segment_sampler\."),
    ("train/stopping.py", r"^hopper_rl\.train\.stopping\."),
]


def results(mutmut: str, cwd: Path | None = None) -> dict[str, str]:
    out = subprocess.run([mutmut, "results", "--all", "true"], capture_output=True, text=True, check=True,
                         cwd=cwd).stdout
    pairs = (line.strip().rsplit(": ", 1) for line in out.splitlines() if ": " in line)
    return {name: status for name, status in pairs}


def mutant_sources(root: Path) -> dict[str, str]:
    """Mutant name -> the source of its mutated function, from the generated ``mutants/`` tree."""
    out: dict[str, str] = {}
    for path in (root / "mutants").rglob("*.py"):
        rel = path.relative_to(root / "mutants").with_suffix("")
        module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        text = path.read_text()
        lines = text.splitlines()  # once per file (ast.get_source_segment splits it on every call)
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef) and "__mutmut_" in node.name and "orig" not in node.name:
                out[f"{module}.{node.name}"] = "\n".join(lines[node.lineno - 1:node.end_lineno])
    return out


def apply_rechecks(status: dict[str, str], rechecked: dict[str, str]) -> dict[str, str]:
    """A kill by the in-process harness (a re-check against newer tests, or its pass over mutants
    mutmut had not reached) counts as a kill. Its "survived" counts as survived only for a mutant
    mutmut never ran (conservative: the harness runs a subset of the tests mutmut would, so mutmut
    could only kill more); for one mutmut ran, mutmut's verdict stands."""
    out = {}
    for n, s in status.items():
        r = rechecked.get(n)
        if s in ("survived", "no tests", "not checked") and r in ("killed", "timeout"):
            s = "killed (re-check)"
        elif s == "not checked" and r == "survived":
            s = "survived"
        out[n] = s
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mutmut", default=str(Path(sys.executable).with_name("mutmut")))
    ap.add_argument("--equivalent", type=Path, help="names of mutants judged equivalent (one per line)")
    ap.add_argument("--survivors", type=Path, help="write the diffs of surviving mutants here")
    ap.add_argument("--recheck", type=Path, action="append", default=[],
                    help="JSON {mutant: 'killed'|'timeout'|'survived'} from benchmarks/mutation_recheck.py")
    ap.add_argument("--previous", type=Path, help="an earlier run's directory (with mutants/) for unchecked mutants")
    ap.add_argument("--previous-recheck", type=Path, action="append", default=[],
                    help="the earlier run's re-check JSON files")
    args = ap.parse_args()
    rechecked: dict[str, str] = {}
    for f in args.recheck:
        rechecked.update(json.loads(f.read_text()))
    status = apply_rechecks(results(args.mutmut), rechecked)
    earlier: set[str] = set()
    if args.previous:
        old_recheck: dict[str, str] = {}
        for f in args.previous_recheck:
            old_recheck.update(json.loads(f.read_text()))
        old = apply_rechecks(results(args.mutmut, cwd=args.previous), old_recheck)
        here, there = mutant_sources(Path(".")), mutant_sources(args.previous)
        for n, s in status.items():
            if s == "not checked" and old.get(n, "not checked") != "not checked" and n in here \
                    and here[n] == there.get(n):
                status[n] = old[n]
                earlier.add(n)
    equivalent: set[str] = set()
    if args.equivalent and args.equivalent.exists():
        equivalent = {line.split("#")[0].strip() for line in args.equivalent.read_text().splitlines()} - {""}
    rows, total = [], Counter()
    survivors: list[str] = []
    for label, pattern in SCOPE:
        names = sorted(n for n in status if re.search(pattern, n))
        c: Counter = Counter()
        for n in names:
            s = status[n]
            c["earlier run"] += n in earlier
            if s == "survived" and n in equivalent:
                s = "equivalent"
            c[s] += 1
            if s in ("survived", "no tests"):
                survivors.append(n)
        ran = sum(v for k, v in c.items() if k not in ("not checked", "earlier run"))
        rows.append((label, len(names), ran, c))
        total.update(c)
    print("| module | mutants | run | of which earlier run | killed | killed (re-check) | survived | equivalent "
          "| no tests | timeout | score |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, n, ran, c in [*rows, ("**all**", sum(r[1] for r in rows), sum(r[2] for r in rows), total)]:
        killed = c["killed"] + c["killed (re-check)"] + c["timeout"]
        denom = ran - c["equivalent"]
        score = f"{100 * killed / denom:.1f} %" if denom else "-"
        print(f"| {label} | {n} | {ran} | {c['earlier run']} | {c['killed']} | {c['killed (re-check)']} "
              f"| {c['survived']} | {c['equivalent']} | {c['no tests']} | {c['timeout']} | {score} |")
    print("\nscore = (killed + killed on re-check + timeout) / (run - equivalent); 'no tests' counts as not killed.")
    if args.survivors:
        with args.survivors.open("w") as f:
            for n in survivors:
                diff = subprocess.run([args.mutmut, "show", n], capture_output=True, text=True).stdout
                body = [line for line in diff.splitlines() if line[:1] in "+-" and line[:3] not in ("+++", "---")]
                f.write(f"{n} ({status[n]})\n" + "\n".join(body) + "\n\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
