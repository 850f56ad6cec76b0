"""The numbers the README and the docs pages quote are the committed results files' numbers, as rounded there.

Every Markdown page is read: ``README.md`` and ``docs/**/*.md`` (a table moved from the README to a page is
checked where it now lives; a row quoted on two pages is checked on both). Sources, all under ``results/``:
``benchmark.json`` (``scripts/benchmark.py``), ``readme_numbers.json`` (``scripts/readme_numbers.py``: TWR on
exp13, the measured paper-exact iteration), ``network_value.json`` (``scripts/network_value.py``: the trainer
against its refinement alone), ``rl_leaderboard.json`` (``scripts/rl_baselines.py``: the RL leaderboard),
``drive_limits_cost.json`` (``scripts/drive_limits_cost.py``), ``paper_protocol_stats.json``
(``scripts/paper_protocol_stats.py``), ``paper_first_network.json`` (``scripts/paper_first_network.py``) and
``robustness*/robustness.md`` (``scripts/robustness.py``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import load_script

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "results"
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?")


def _pages() -> dict[str, str]:
    """Every committed Markdown page, by its path from the repository root."""
    paths = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    return {p.relative_to(ROOT).as_posix(): p.read_text() for p in paths}


PAGES = _pages()


def _json(name: str) -> dict:
    return json.loads((RESULTS / name).read_text())


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _rows(prefix: str, pages: dict[str, str]) -> list[tuple[str, list[str]]]:
    """The cells of every table row starting with ``prefix``: at most one per page, at least one in all."""
    found = []
    for name, text in pages.items():
        rows = [line for line in text.splitlines() if line.startswith(prefix)]
        assert len(rows) <= 1, f"{name}: expected one table row starting with {prefix!r}, found {len(rows)}"
        found += [(name, _cells(r)) for r in rows]
    assert found, f"no page has a table row starting with {prefix!r} (README.md, docs/**/*.md)"
    return found


def _quoted(cell: str, k: int = 0) -> str:
    found = NUMBER.findall(cell.replace("**", ""))
    assert len(found) > k, f"cell {cell!r}: expected a number"
    return found[k]


def _agrees(quoted: str, value: float) -> bool:
    """``value`` rounded as the page rounds it (its number of decimals) gives ``quoted``."""
    decimals = len(quoted.split(".")[1]) if "." in quoted else 0
    return abs(float(quoted) - value) <= 0.5 * 10 ** (-decimals) + 1e-12


EXP13_CELLS = [
    ("| constrained optimum", 1, 0, "benchmark.json", ("trainer", "optimum", "rmse_n")),
    ("| **trainer, default", 1, 0, "benchmark.json", ("trainer", "exp13", "rmse_n")),
    ("| **trainer, default", 2, 0, "benchmark.json", ("trainer", "ratio_to_optimum")),
    ("| **trainer, default", 3, 1, "benchmark.json", ("trainer", "exp13", "iterations")),
    ("| the paper's loop (refinement off", 1, 0, "benchmark.json", ("trainer", "paper_algorithm_fast_net", "rmse_n")),
    ("| the paper's loop (refinement off", 2, 0, "benchmark.json",
     ("trainer", "paper_algorithm_fast_net", "ratio_to_optimum")),
    ("| time-waveform replication", 1, 0, "readme_numbers.json", ("twr_exp13", "rmse_n")),
    ("| time-waveform replication", 2, 0, "readme_numbers.json", ("twr_exp13", "rmse_ratio_to_optimal")),
    ("| the paper's exact settings", 1, 0, "readme_numbers.json", ("paper_exact_iteration", "rmse_n")),
    ("| the paper's exact settings", 3, 0, "readme_numbers.json", ("paper_exact_iteration", "iteration_wall_s")),
]


def check_exp13_cell(pages: dict[str, str], prefix: str, cell: int, k: int, source: str, path: tuple) -> None:
    value = _json(source)
    for key in path:
        value = value[key]
    for name, cells in _rows(prefix, pages):
        quoted = _quoted(cells[cell], k)
        assert _agrees(quoted, float(value)), \
            f"{name} {prefix!r} cell {cell}: {quoted} but results/{source} {'.'.join(path)} = {value}"


@pytest.mark.parametrize("prefix,cell,k,source,path", EXP13_CELLS)
def test_exp13_table_matches_the_results_files(prefix: str, cell: int, k: int, source: str, path: tuple) -> None:
    check_exp13_cell(PAGES, prefix, cell, k, source, path)


def test_exp13_table_is_in_the_readme_and_on_the_results_page() -> None:
    for prefix, *_ in EXP13_CELLS:
        names = {name for name, _ in _rows(prefix, PAGES)}
        assert {"README.md", "docs/results.md"} <= names, (prefix, names)


def test_a_changed_number_is_caught() -> None:
    """The check fails on a page whose quoted optimum is off by one unit of its last digit."""
    prefix, cell, k, source, path = EXP13_CELLS[0]
    line = next(r for r in PAGES["README.md"].splitlines() if r.startswith(prefix))
    cells = line.split("|")
    quoted = _quoted(cells[cell + 1])
    decimals = len(quoted.split(".")[1]) if "." in quoted else 0
    wrong = f"{float(quoted) + 10 ** -decimals:.{decimals}f}"
    cells[cell + 1] = cells[cell + 1].replace(quoted, wrong, 1)
    mutated = {"README.md": PAGES["README.md"].replace(line, "|".join(cells))}
    with pytest.raises(AssertionError, match=wrong):
        check_exp13_cell(mutated, prefix, cell, k, source, path)


def test_twr_row_is_on_exp13_itself() -> None:
    doc = _json("readme_numbers.json")["twr_exp13"]
    assert doc["config"] == "configs/exp13.yaml"
    bench = _json("benchmark.json")["trainer"]["optimum"]["rmse_n"]
    from shaker_run.config import load_config

    # the same reference as the trainer's rows: two solves, each within the QP's relative gap of the optimum
    qp_tolerance = load_config(ROOT / doc["config"]).optimal.tolerance
    assert doc["optimal_rmse_n"] == pytest.approx(bench, rel=qp_tolerance)


def _matches(pattern: str, flags: int = 0) -> list[tuple[str, re.Match]]:
    found = [(name, m) for name, text in PAGES.items() for m in re.finditer(pattern, text, flags)]
    assert found, f"no page has the sentence {pattern[:60]!r}…"
    return found


def test_network_value_sentence_matches_its_results_file() -> None:
    rows = {r["config"]: r for r in _json("network_value.json")["rows"]}
    exp13 = rows["configs/exp13.yaml"]
    values = (exp13["refinement_alone_from_zero"]["rmse_n"], exp13["refinement_alone_over_optimum"],
              exp13["trainer"]["rmse_n"], exp13["trainer_over_optimum"])
    for name, m in _matches(r"refinement alone from 0 V[^.]*?reaches \*\*([\d.]+) N\*\* \(([\d.]+) ×\) against the "
                            r"trainer's ([\d.]+) N \(([\d.]+) ×\)"):
        for quoted, value in zip(m.groups(), values):
            assert _agrees(quoted, value), (name, quoted, value)


def test_paper_yaml_runs_quoted_in_the_faithful_loop_section_match_their_records() -> None:
    doc = _json("readme_numbers.json")
    recorded = [row["rmse_n"] for row in doc["paper_matlab_run"]["iterations_recorded"]]
    for name, m in _matches(r"after \(`paper\.yaml` with the Matlab options.*?\*\*([\d.]+) → ([\d.]+) → ([\d.]+) N\*\*",
                            re.S):
        assert len(recorded) == len(m.groups())
        for quoted, value in zip(m.groups(), recorded):
            assert _agrees(quoted, value), (name, quoted, value)
    for name, m in _matches(r"before \(`paper\.yaml` of[^*]*\*\*([\d.]+) N\*\*"):
        assert _agrees(m.group(1), doc["paper_exact_iteration"]["rmse_n"]), name


def test_rl_leaderboard_is_its_results_file_and_the_pages_quote_it() -> None:
    """``results/rl_leaderboard.md`` is generated from ``results/rl_leaderboard.json`` (scripts/rl_baselines.py),
    and the RL page's table rows are its rows."""
    script = load_script("rl_baselines")
    doc = _json("rl_leaderboard.json")
    board = (RESULTS / "rl_leaderboard.md").read_text()
    assert board == script.leaderboard(doc), \
        "results/rl_leaderboard.md: regenerate it with scripts/rl_baselines.py --from-json"
    rows = [line for line in board.splitlines() if line.startswith("| ") and not line.startswith("| method")]
    for prefix in ("| zero drive", "| BC (", "| PPO (`configs/rl/ppo.yaml`)", "| ppo_lowstd (", "| ppo_long (", "| sac_tuned ("):
        row = next(line for line in rows if line.startswith(prefix))
        for name, cells in _rows(prefix, PAGES):
            assert cells == _cells(row), (name, prefix)


def test_rl_agents_tables_are_rows_of_the_rl_report() -> None:
    """The kept agents' tables (shifted plant, -v2) quote ``results/rl_report.md`` (scripts/rl_report.py --agents-eval),
    and the -v2 leaderboard's row its ``results/rl_leaderboard_v2.md``."""
    written = set((RESULTS / "rl_report.md").read_text().splitlines())
    row = re.compile(r"^\| [a-z_0-9]+ \| \d+(, \d+)* \| ")  # "| ppo_long | 0, 1, 2, 3, 4 | ..."
    quoted = [(name, line) for name, text in PAGES.items() for line in text.splitlines() if row.match(line)]
    assert len(quoted) >= 20
    for name, line in quoted:
        assert line in written, f"{name}: not a row of results/rl_report.md (rerun scripts/rl_report.py): {line}"
    board = set((RESULTS / "rl_leaderboard_v2.md").read_text().splitlines())
    v2 = [line for text in PAGES.values() for line in text.splitlines() if line.startswith("| ppo_long_v2 (")]
    assert v2 and all(line in board for line in v2)


def test_drive_limits_table_matches_its_results_file() -> None:
    """The smooth-drives cost table (``scripts/drive_limits_cost.py`` -> ``results/drive_limits_cost.json``)."""
    rows = {(r["experiment"], r["method"], r["limits"]): r for r in _json("drive_limits_cost.json")["rows"]}
    quoted = [(name, line) for name, text in PAGES.items() for line in text.splitlines()
              if re.match(r"\| exp1[13] \| (optimal|ilc) \| (none|slew|band)", line)]
    assert len(quoted) >= 6
    for name, line in quoted:
        cells = _cells(line)
        r = rows[(cells[0], cells[1], cells[2])]
        assert _agrees(_quoted(cells[3]), r["rmse_n"]), (name, line)
        assert _agrees(_quoted(cells[4].lstrip("x")), r["rmse_ratio"]), (name, line)
        assert _agrees(_quoted(cells[5]), r["drive_max_slew_v_per_s"]), (name, line)


def test_paper_protocol_table_is_the_scripts_table_of_its_results_file() -> None:
    """The protocol table is ``scripts/paper_protocol_stats.py --table`` of ``results/paper_protocol_stats.json``."""
    script = load_script("paper_protocol_stats")
    table = script.markdown_table(_json("paper_protocol_stats.json"))
    assert any(table in text for text in PAGES.values()), \
        "paste `python scripts/paper_protocol_stats.py --table` into the protocol section (docs/ilc.md)"


def test_first_network_table_is_the_scripts_table_of_its_results_file() -> None:
    """The first-network table is ``scripts/paper_first_network.py --table`` of ``results/paper_first_network.json``."""
    script = load_script("paper_first_network")
    table = script.markdown_table(_json("paper_first_network.json"))
    assert "| exp13 | (d) the paper's 1500-500-1" in table
    assert any(table in text for text in PAGES.values()), \
        "paste `python scripts/paper_first_network.py --table` into the protocol section (docs/ilc.md)"


def test_readme_first_network_sentence_matches_its_results_file() -> None:
    """The README's sentence on the paper's start: the first network's RMSE at the configs' size and at the
    paper's, from ``results/paper_first_network.json``."""
    exp13 = _json("paper_first_network.json")["results"]["exp13"]
    values = (exp13["paper"]["summary"]["rmse_n"]["mean"], exp13["size_1500_500"]["summary"]["rmse_n"]["mean"])
    found = _matches(r"first\s+network\s+scores\s+\*\*([\d.]+) N\*\*\s+at\s+the\s+configs'\s+150-32\s+and\s+"
                     r"\*\*([\d.]+) N\*\*\s+at\s+the\s+paper's\s+1500-500-1")
    assert any(name == "README.md" for name, _ in found)
    for name, m in found:
        for quoted, value in zip(m.groups(), values):
            assert _agrees(quoted, value), (name, quoted, value)


ROBUSTNESS_HEADER = "| experiment | condition | ±p (%) | plants |"


def check_robustness_rows(pages: dict[str, str]) -> int:
    """Every row of a page's robustness table is a row of a committed ``robustness.md``; returns the rows seen."""
    written = {line for path in RESULTS.glob("robustness*/robustness.md") for line in path.read_text().splitlines()
               if line.startswith("| exp")}
    seen = 0
    for name, text in pages.items():
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if not line.startswith(ROBUSTNESS_HEADER):
                continue
            for row in lines[i + 2:]:
                if not row.startswith("|"):
                    break
                assert row in written, f"{name}: robustness row not in results/robustness*/robustness.md: {row}"
                seen += 1
    return seen


def test_robustness_tables_are_the_scripts_rows() -> None:
    """The lab-loop robustness tables quote ``scripts/robustness.py``'s ``results/robustness*/robustness.md``."""
    assert check_robustness_rows(PAGES) >= 12 + 6


def test_a_changed_robustness_ratio_is_caught() -> None:
    text = PAGES["docs/results.md"]
    row = next(line for line in text.splitlines() if line.startswith("| exp06 | mismatch | 5 |"))
    with pytest.raises(AssertionError, match="robustness row"):
        check_robustness_rows({"docs/results.md": text.replace(row, row.replace("1.14 / 1.18", "1.15 / 1.18", 1))})


def test_no_table_repeats_its_header_as_a_data_row() -> None:
    """A header line repeated right under its separator renders as a data row."""
    for name, text in PAGES.items():
        lines = text.splitlines()
        for i in range(2, len(lines)):
            if lines[i].startswith("|") and lines[i] == lines[i - 2] and set(lines[i - 1]) <= set("|-: "):
                raise AssertionError(f"{name}:{i + 1}: the table's header repeated as its first row")


def test_experiment_labels_name_their_configs_pace() -> None:
    """'exp06 bouncing at 2 Hz' and the like name the pace of the config they stand for (Table 1)."""
    import yaml

    labels = [(name, m) for name, text in PAGES.items()
              for m in re.findall(r"\b(exp\d\d) \(?(bouncing|walking) at (\d+(?:\.\d+)?) Hz", text)]
    assert labels, "no 'expNN bouncing/walking at N Hz' label found (the pattern is out of date?)"
    for page, (name, kind, pace) in labels:
        ref = yaml.safe_load((ROOT / "configs" / f"{name}.yaml").read_text())["reference"]
        assert (ref["synthetic"], float(ref["pace_hz"])) == (kind, float(pace)), \
            f"{page} calls {name} '{kind} at {pace} Hz'; configs/{name}.yaml has {ref['synthetic']} at {ref['pace_hz']} Hz"
