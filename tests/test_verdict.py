"""experiments/VERDICT.md: every number in it is in a results table, and its generated blocks are what
``experiments/verdict.py`` computes from the committed tables (a number edited by hand fails).

The tracing tests read text only and run in the default suite; the ones that recompute the
statistics import the ``stats`` extra (lifelines, rliable) and carry the ``stats`` marker
(``make test-stats``)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXP = ROOT / "experiments"
VERDICT = EXP / "VERDICT.md"

# References, not measurements: section, table, figure, equation and issue numbers, dates, commit
# hashes, the paper's year and venue; code spans and link targets (commands, paths) are not prose
_NOT_NUMBERS = [
    r"```.*?```", r"`[^`]*`", r"\]\([^)]*\)", r"<!--.*?-->",
    r"\b(?:Tables?|Figs?\.|Eqs?\.|indicators?|issue|session|§)\s*[\d.]+(?:\s*(?:[–-]|,|and)\s*[\d.]+)*",
    r"§\s*[\d.]+", r"\b\d{4}-\d{2}-\d{2}\b", r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b",
    r"\b(?:Astronautica|NeurIPS|et al\.,?)\s+\d{4}\b", r"\b\d-D\b",
]
# 1,646 / 1 646 / 200 000 / 0.044 / 12; a thousands group needs exactly three digits after it
_NUMBER = re.compile(r"(?<![\w.])\d{1,3}(?:[, \u202f]\d{3})+(?:\.\d+)?(?![\d])|(?<![\w.])\d+(?:\.\d+)?(?![\w])")


def strip_references(text: str) -> str:
    for pattern in _NOT_NUMBERS:
        text = re.sub(pattern, " ", text, flags=re.S)
    return text


def numbers_in(text: str) -> list[str]:
    """Every number of ``text`` with its thousands separators removed (``1,646`` -> ``1646``)."""
    return [re.sub(r"[, \u202f]", "", m) for m in _NUMBER.findall(text)]


def table_values(texts: list[str]) -> tuple[set[str], list[float]]:
    found = [n for t in texts for n in numbers_in(t)]
    return set(found), [float(n) for n in found]


def traced(token: str, exact: set[str], values: list[float]) -> bool:
    """An integer must appear as it is; a decimal with d digits must be a table value rounded to d."""
    if "." not in token:
        return token in exact or any(v == int(token) for v in values)
    d = len(token.split(".")[1])
    v0 = float(token)
    return token in exact or any(abs(v - v0) <= 0.5 * 10 ** -d + 1e-12 for v in values)


def linked_tables(md: Path) -> list[Path]:
    """The repository's results files a Markdown page links to (tables, JSON, CSV, configs)."""
    out = []
    for target in re.findall(r"\]\(([^)#\s]+)", md.read_text()):
        path = (md.parent / target).resolve()
        if path.is_file() and path.suffix in {".md", ".json", ".csv", ".yaml", ".jsonl"} and ROOT in path.parents:
            out.append(path)
    return out


def untraced(verdict_text: str, tables: list[str]) -> list[str]:
    exact, values = table_values(tables)
    return [n for n in numbers_in(strip_references(verdict_text)) if not traced(n, exact, values)]


def _tables() -> list[str]:
    return [p.read_text() for p in linked_tables(VERDICT)]


def test_number_extraction_reads_separators_and_skips_references() -> None:
    text = ("first success 35,629 frames in 9 of 10, 1 646 CPU-seconds, 0.044–0.155; Table 3, Figs. 11–12, "
            "§4.2.2, issue 22, commit 77105f5, `seed=range(10)`, [x](a/b1.md), NeurIPS 2021")
    assert numbers_in(strip_references(text)) == ["35629", "9", "10", "1646", "0.044", "0.155"]


def test_tracing_rounds_decimals_but_not_integers() -> None:
    exact, values = table_values(["| 0.044 | 35,629 | 12 |"])
    assert traced("0.04", exact, values) and traced("35629", exact, values) and traced("12", exact, values)
    assert not traced("0.05", exact, values) and not traced("35630", exact, values) and not traced("13", exact, values)


def test_verdict_links_the_generated_statistics() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in linked_tables(VERDICT)}
    assert {"experiments/protocol/statistics.md", "experiments/protocol/screening.md",
            "experiments/agents/README.md"} <= names


def test_every_number_in_verdict_is_in_a_linked_results_table() -> None:
    assert untraced(VERDICT.read_text(), _tables()) == []


def _perturbed_claim(text: str) -> str:
    """The generated "K of 40 runs succeed" of the B + 1-4 % maps in VERDICT.md (exactly one)."""
    found = re.findall(r"\d+ of 40 runs succeed", text)
    assert len(found) == 1, found
    return found[0]


def test_a_number_edited_by_hand_is_not_traced() -> None:
    text = VERDICT.read_text()
    claim = _perturbed_claim(text)  # the generated claim this test edits, e.g. "17 of 40 runs succeed"
    assert untraced(text.replace(claim, claim.replace(" of 40 ", " of 4013 ")), _tables()) == ["4013"]
    assert untraced(text + "\nfirst success at 123,457 frames\n", _tables()) == ["123457"]


def test_long_budget_summary_rows_are_filled() -> None:
    text = (EXP / "protocol" / "long_budget.md").read_text()
    block = text.split("<!-- verdict.py: summary, begin -->", 1)[1].split("<!-- verdict.py: summary, end -->")[0]
    rows = [line for line in block.splitlines() if line.startswith("| ") and not line.startswith("| sweep")]
    assert [r.split(" | ")[0] for r in rows] == ["| defaults (`multirun/long1m`)",
                                                 "| `paper` preset (`multirun/preset1m`)"]
    # the defaults' first successes, counted from the runs themselves (terrain B's runs at 1 000 000 frames)
    runs = json.loads((EXP / "terrainB" / "results" / "runs.json").read_text())
    long_runs = [r for r in runs if r["agent"] == "double_dueling" and r["frames"] == 1_000_000]
    assert len(long_runs) == 10
    assert rows[0].split(" | ")[2] == f"{sum(r['first_success'] is not None for r in long_runs)}/10"
    assert re.fullmatch(r"\d+/10", rows[1].split(" | ")[2])


# ---------------------------------------------------------------- recomputed (the stats extra)

def _verdict_module():
    sys.path.insert(0, str(EXP))
    try:
        import verdict
    finally:
        sys.path.remove(str(EXP))
    return verdict


@pytest.mark.stats
def test_kaplan_meier_median_of_known_cases() -> None:
    v = _verdict_module()
    assert v.km([1.0, 2.0, 3.0, 4.0, 5.0], [9.0] * 5)["median"] == 3.0
    # S: 0.8 after 1, 0.6 after 2, 3 censored, 0.3 after 4: the median is 4 (a mean over the three
    # successes would say 2.33)
    k = v.km([1.0, 2.0, None, 4.0, None], [9.0, 9.0, 3.0, 9.0, 5.0])
    assert (k["median"], k["events"], k["n"]) == (4.0, 3, 5)
    never = v.km([None, None, 7.0], [10.0, 10.0, 10.0])
    assert never["median"] == float("inf") and v.km_text(never).startswith("not reached (> 10;")


@pytest.mark.stats
def test_a_median_is_placed_against_the_papers_window_with_its_ci() -> None:
    v = _verdict_module()
    inf = float("inf")
    assert v.against_window({"median": inf, "lo": 75_182.0, "hi": inf}) == "comparable or later"
    assert v.against_window({"median": inf, "lo": 190_000.0, "hi": inf}) == "later"
    assert v.against_window({"median": 150_000.0, "lo": 1.0, "hi": 2.0}) == "comparable"
    assert v.against_window({"median": 18_821.0, "lo": 3_724.0, "hi": 62_397.0}) == "sooner"
    assert v.against_window({"median": 18_821.0, "lo": 3_724.0, "hi": 120_000.0}) == "comparable or sooner"


@pytest.mark.stats
def test_bootstrap_is_stratified_by_experiment() -> None:
    v = _verdict_module()
    # one experiment all 0, one all 1: resampling seeds within each keeps the mean at exactly 0.5;
    # resampling the 20 runs together would not
    b = v.bootstrap_mean(np.array([[0.0, 1.0]] * 10))
    assert (b["mean"], b["lo"], b["hi"]) == (0.5, 0.5, 0.5)
    c = v.bootstrap_mean(np.array([[0.0], [1.0]] * 5))
    assert c["mean"] == 0.5 and c["lo"] < 0.5 < c["hi"]


@pytest.mark.stats
def test_split_reports_bands_not_a_mean() -> None:
    v = _verdict_module()
    discrete = [0.02, 0.13, 0.97, 0.98, 0.85, 0.99, 0.06, 0.99, 0.0, 0.64]
    assert v.split_text(discrete) == "5 at 0.85–0.99, 1 at 0.64, 4 at 0.00–0.13 (of 10)"
    assert v.fisher_exact_p(3, 3, 0, 3) == pytest.approx(0.1)


@pytest.mark.stats
def test_committed_files_are_what_the_tables_give() -> None:
    r = subprocess.run([sys.executable, str(EXP / "verdict.py"), "--check"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.stats
def test_check_fails_on_a_hand_edit_and_follows_the_runs(tmp_path: Path) -> None:
    v = _verdict_module()
    root = tmp_path / "experiments"
    shutil.copytree(EXP, root, ignore=shutil.ignore_patterns("*.png"))
    verdict = root / "VERDICT.md"
    claim = _perturbed_claim(verdict.read_text())
    k = int(claim.split()[0])
    verdict.write_text(verdict.read_text().replace(claim, claim.replace(f"{k} of 40", f"{k + 1} of 40")))
    assert v.outputs(root)[verdict] != verdict.read_text()  # the hand edit is undone by a rebuild
    window = re.compile(r"(\d+) before the paper's window, (\d+) within, (\d+) after, (\d+) never")
    before = v.outputs(root)[verdict]
    b, w, a, never = map(int, window.search(before.split("On B + 1–4 %")[1].split("|")[0]).groups())
    ones = int(re.search(r"perturb1pct (\d+)/10", before).group(1))
    runs_path = root / "perturb1pct" / "results" / "runs.json"
    runs = json.loads(runs_path.read_text())
    # a seed of the paper's agent without a success gets one, after the paper's window
    failed = next(r for r in runs if r["agent"] == "double_dueling" and r["frames"] == 200_000
                  and r["first_success"] is None)
    failed["first_success"] = {"frames": 190_000, "seconds": 1.0, "episode": 9}
    runs_path.write_text(json.dumps(runs))
    text = v.outputs(root)[verdict]
    clause = text.split("On B + 1–4 %")[1].split("|")[0]
    assert f"perturb1pct {ones + 1}/10" in text and f"{k + 1} of 40 runs succeed" in clause
    assert window.search(clause).groups() == tuple(map(str, (b, w, a + 1, never - 1)))


@pytest.mark.stats
def test_missing_extra_or_table_is_one_line(tmp_path: Path) -> None:
    root = tmp_path / "experiments"
    shutil.copytree(EXP, root, ignore=shutil.ignore_patterns("*.png"))
    (root / "terrainA" / "results" / "runs.json").unlink()
    v = _verdict_module()
    with pytest.raises(SystemExit, match=r"error: .*terrainA/results/runs.json missing"):
        v.outputs(root)
