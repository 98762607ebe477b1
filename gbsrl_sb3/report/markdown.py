"""The tables in Markdown, as the paper writes them: rates as ``99%``, steps rounded, each cell
``mean [lo, hi]`` with its number of seeds where it differs from its row's.

The sections of ``tables.md`` (Table I with the success IQM, Table II, the probability of
improvement) and ``generalisation.md``, from the rows that :mod:`gbsrl_sb3.report.tables`
computes; each function returns its lines or text, and writes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

from gbsrl_sb3.report.stats import Estimate, seeds_label
from gbsrl_sb3.store.records import Metric


def distance_label(d: float) -> str:
    """The arrival distance as written in column names and headers: ``1.0``, ``0.8``, ``0.3``.

    :param d: metres
    """
    return str(float(d))


def percent(value: float) -> str:
    """A rate as a percentage: ``0.99`` -> ``99%`` (``-`` for nan).

    :param value: a fraction
    """
    return "-" if math.isnan(value) else f"{100 * value:.0f}%"


def steps(value: float) -> str:
    """Steps rounded: ``125.4`` -> ``125`` (``-`` for nan).

    :param value: a number of steps
    """
    return "-" if math.isnan(value) else f"{value:.0f}"


def number_format(metric: Metric) -> Callable[[float], str]:
    """How a metric's cells are written: rates as percentages (:func:`percent`), steps rounded (:func:`steps`).

    :param metric: a declared metric
    """
    return percent if metric.is_rate else steps


def probability(value: float) -> str:
    """A probability to two decimals: ``0.875`` -> ``0.88`` (``-`` for nan).

    :param value: a probability
    """
    return "-" if math.isnan(value) else f"{value:.2f}"


def with_interval(fmt: Callable[[float], str], value: float, lo: float, hi: float, n: int, row_seeds: int) -> str:
    """``98% [97%, 99%]``; no interval with one seed; the cell's seeds when they differ from the row's.

    :param fmt: how a number is written
    :param value: the estimate (``-`` for nan)
    :param lo: its interval's lower end
    :param hi: its upper end
    :param n: the cell's seeds
    :param row_seeds: the row's seeds
    """
    if math.isnan(value):
        return "-"
    text = fmt(value) + (f" [{fmt(lo)}, {fmt(hi)}]" if n >= 2 and not math.isnan(lo) else "")
    return text + (f" ({seeds_label(n)})" if n != row_seeds else "")


def cell_text(estimate: Estimate, fmt: Callable[[float], str], row_seeds: int, iqm: bool = False) -> str:
    """A cell: the mean (or IQM) with its interval.

    :param estimate: the cell's estimate
    :param fmt: how a number is written
    :param row_seeds: the row's seeds
    :param iqm: show the IQM instead of the mean
    """
    if iqm:
        return with_interval(fmt, estimate.iqm, estimate.iqm_lo, estimate.iqm_hi, estimate.n_seeds, row_seeds)
    return with_interval(fmt, estimate.mean, estimate.lo, estimate.hi, estimate.n_seeds, row_seeds)


def md_table(header: Sequence[str], body: Iterable[Sequence[str]]) -> list[str]:
    """A GitHub-flavoured Markdown table.

    :param header: the column headers
    :param body: the rows' cells
    :return: its lines
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return lines


def one_seed_note(rows: Sequence[dict]) -> list[str]:
    """A line naming the configs (rows) with one seed, which have no interval.

    :param rows: a table's rows (``config``, ``n_seeds``)
    :return: the line and a blank one, or nothing when every config has several seeds
    """
    names = list(dict.fromkeys(row["config"] for row in rows if row["n_seeds"] == 1))
    return [f"1 seed, so no interval: {', '.join(names)}.", ""] if names else []


def table1_distances(rows: Sequence[dict]) -> list[float]:
    """The arrival distances of Table I rows, as in their columns (largest first).

    :param rows: Table I's rows
    """
    return list(dict.fromkeys(d for row in rows for (_, d) in row["_estimates"]))


def table1_markdown(rows: Sequence[dict], metrics: Sequence[Metric], iqm: Metric) -> list[str]:
    """Table I, and the success IQM per arrival distance.

    :param rows: Table I's rows (:func:`gbsrl_sb3.report.tables.table1_rows`)
    :param metrics: its metrics, in column order
    :param iqm: the metric whose IQM is shown
    :return: the lines
    """
    distances = table1_distances(rows)
    header = ["Config", "N", "Seeds"] + [f"{m.title} @ {distance_label(d)} m" for d in distances for m in metrics]
    body = [[row["config"], str(row["n_agents"]), str(row["n_seeds"])]
            + [cell_text(row["_estimates"][(m.name, d)], number_format(m), row["n_seeds"])
               for d in distances for m in metrics] for row in rows]
    iqm_header = ["Config", "N", "Seeds"] + [f"{iqm.header} IQM @ {distance_label(d)} m" for d in distances]
    iqm_body = [[row["config"], str(row["n_agents"]), str(row["n_seeds"])]
                + [cell_text(row["_estimates"][(iqm.name, d)], number_format(iqm), row["n_seeds"], iqm=True)
                   for d in distances]
                for row in rows]
    lines = ["## Table I: success, collisions and steps per arrival distance (training N, mean over seeds)", ""]
    lines += [*md_table(header, body), "", "Steps: mean length of successful episodes (over the seeds with a success).",
              "", *one_seed_note(rows)]
    lines += ["### Success rate: interquartile mean (IQM) over seeds", "",
              "The mean of the middle 50% of the seeds (rliable's IQM); with fewer than 4 seeds it equals the mean.", ""]
    return [*lines, *md_table(iqm_header, iqm_body), ""]


def table2_markdown(rows: Sequence[dict], metrics: Sequence[Metric]) -> list[str]:
    """Table II.

    :param rows: its rows (:func:`gbsrl_sb3.report.tables.table2_rows`)
    :param metrics: its metrics, in column order
    :return: the lines
    """
    header = ["Config", "N", "Arrival distance", "Seeds"] + [m.title for m in metrics]
    body = [[row["config"], str(row["n_agents"]), f"{row['arrival_distance']:g} m", str(row["n_seeds"])]
            + [cell_text(row["_estimates"][m.name], number_format(m), row["n_seeds"]) for m in metrics] for row in rows]
    return ["## Table II: scalability in the number of robots N", "", *md_table(header, body), "",
            *one_seed_note(rows)]


def improvement_markdown(columns: Sequence[str], rows: Sequence[dict], reference: str, names: Sequence[str]) -> list[str]:
    """The probability of improvement of the reference over each config.

    :param columns: the columns of ``improvement.csv``, the probability and its interval last
    :param rows: its rows (:func:`gbsrl_sb3.report.tables.improvement_rows`)
    :param reference: the reference config
    :param names: every config name
    :return: the lines
    """
    lines = [f"## Probability of improvement of `{reference}` (success rate)", ""]
    if reference not in names:
        return [*lines, f"No run of config `{reference}`: nothing to compare.", ""]
    if not rows:
        return [*lines, f"No other config shares a cell (N, arrival distance) with `{reference}`.", ""]
    lines += [f"P({reference} > config): the probability that a seed of `{reference}` has a higher success rate than "
              "a seed of the config in that cell (ties count half: 0.5 for equal configs), with its 95% interval "
              "from resampling both configs' seeds.", ""]
    header = ["Config", "N", "Arrival distance", f"Seeds ({reference} / config)", f"P({reference} > config)"]
    body = []
    for row in rows:
        n_ref, n = row["n_seeds_reference"], row["n_seeds"]
        p, lo, hi = (row[c] for c in columns[-3:])
        text = probability(p) + (f" [{probability(lo)}, {probability(hi)}]" if not math.isnan(lo) else " (1 seed)")
        body.append([row["config"], str(row["n_agents"]), f"{row['arrival_distance']:g} m", f"{n_ref} / {n}", text])
    return [*lines, *md_table(header, body), ""]


def generalisation_markdown(rows: Sequence[dict], scenarios: Sequence[str], arrival: float, success: str,
                            collisions: str, need: str | None = None, alone: str | None = None,
                            length: str | None = None) -> str:
    """The generalisation matrix: the success rate with its interval, the collision rate in brackets;
    then the steps of the successful episodes; then, when some run was evaluated without its screen,
    the learned safety: the intervention rate / the collision rate without the screen.

    :param rows: its rows (:func:`gbsrl_sb3.report.tables.generalisation_rows`)
    :param scenarios: its scenarios, in column order
    :param arrival: its arrival distance
    :param success: the success rate's name in the rows' keys (``success@<scenario>``, ``success_lo@...``)
    :param collisions: the collision rate's
    :param need: the intervention rate's (None: no learned-safety table)
    :param alone: the unscreened collision rate's
    :param length: the mean steps' (``steps@<scenario>``, ``_lo``, ``_hi``, ``_seeds``; None: no steps table)
    :return: the text
    """
    header = ["config", "trained on", "seeds", *scenarios]

    def matrix(cell: Callable[[dict, str], str]) -> list[str]:  # one table: a row per config, a cell per scenario
        return md_table(header, ([row["config"], row["train_scenario"], str(row["n_seeds"]),
                                  *(cell(row, s) for s in scenarios)] for row in rows))

    def success_cell(row: dict, s: str) -> str:
        n = row["n_seeds"]
        text = with_interval(percent, row[f"{success}@{s}"], row[f"{success}_lo@{s}"], row[f"{success}_hi@{s}"], n, n)
        coll = row[f"{collisions}@{s}"]
        return text if math.isnan(coll) else f"{text} ({percent(coll)})"

    lines = [f"# Generalisation: success (collisions) at arrival distance {arrival:g} m, mean over seeds [95% interval]",
             "", *matrix(success_cell)]
    if length:
        lines += ["", "## Steps of the successful episodes, mean over the seeds with a success [95% interval]", "",
                  *matrix(lambda row, s: with_interval(steps, row[f"{length}@{s}"], row[f"{length}_lo@{s}"],
                                                       row[f"{length}_hi@{s}"], row[f"{length}_seeds@{s}"],
                                                       row["n_seeds"]))]
    if need and alone and any(not math.isnan(row.get(f"{alone}@{s}", math.nan)) for row in rows for s in scenarios):
        lines += ["", "## Learned safety: interventions of the screen / collisions without it (`--no-screen`), "
                  "mean over seeds", "",
                  *matrix(lambda row, s: " / ".join("-" if math.isnan(v) else percent(v)
                                                    for v in (row[f"{need}@{s}"], row[f"{alone}@{s}"])))]
    return "\n".join(lines) + "\n"


def _kilo(value: float) -> str:
    """Agent-steps in thousands: ``251904`` -> ``252k`` (``-`` for nan)."""
    return "-" if math.isnan(value) else f"{value / 1000:.0f}k"


def _seconds(value: float) -> str:
    """Seconds rounded: ``93.4`` -> ``93 s`` (``-`` for nan)."""
    return "-" if math.isnan(value) else f"{value:.0f} s"


def efficiency_markdown(rows: Sequence[dict], reference: str, window: int) -> list[str]:
    """Sample efficiency per config (:func:`gbsrl_sb3.report.efficiency.efficiency_rows`).

    :param rows: its rows
    :param reference: the config of the probability column
    :param window: the rolling window, world episodes (stated in the text)
    :return: the lines (none without rows)
    """
    if not rows:
        return []
    lines = ["## Sample efficiency (training, from monitor.csv)", "",
             f"Agent-steps and training seconds until the rolling success rate over the last {window} world episodes "
             "first reaches 90% / 95% (a seed that never does counts at its budget: `reached` says how many did), and "
             "the area under that curve over the budget (1.0: successful from the first episode on); mean over seeds "
             f"[95% interval]. P({reference} > config): that a seed of `{reference}` has the larger area.", ""]
    header = ["Config", "Seeds", "Steps to 90%", "Seconds to 90%", "Steps to 95%", "Reached 90% / 95%",
              "Area under success", f"P({reference} > config)"]
    body = []
    for r in rows:
        n = r["n_seeds"]
        p = r["p_auc_improvement"]
        body.append([r["config"], str(n),
                     with_interval(_kilo, r["steps_to_90"], r["steps_to_90_lo"], r["steps_to_90_hi"], n, n),
                     with_interval(_seconds, r["seconds_to_90"], r["seconds_to_90_lo"], r["seconds_to_90_hi"], n, n),
                     with_interval(_kilo, r["steps_to_95"], r["steps_to_95_lo"], r["steps_to_95_hi"], n, n),
                     f"{r['reached_90']} / {r['reached_95']}",
                     with_interval(probability, r["success_auc"], r["success_auc_lo"], r["success_auc_hi"], n, n),
                     "-" if math.isnan(p) else probability(p) + (
                         f" [{probability(r['p_auc_improvement_lo'])}, {probability(r['p_auc_improvement_hi'])}]"
                         if not math.isnan(r["p_auc_improvement_lo"]) else "")])
    return [*lines, *md_table(header, body), ""]
