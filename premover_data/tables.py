"""The revision's tables (arXiv 2605.12160) from the pipelines' rollout folders (`premover-data show tables`): Table
2's layout (per condition, each method's success and Wall with the seeds' spread, and its Relative Wall, LIBERO as
the mean over its suites beside VLA-Arena's row), Wall per suite, and Figure 1's waiting share (the time Full-prompt
waits for the instruction, a share of its Wall), each as Markdown, PNG and JSON, the paper's numbers beside ours.
The same layout is Table 3's (the ablations `gate` and `inject`) and Table 5's (`fixed:N`): a table's rows are the
methods its rollouts ran.

A folder's benchmark, suite, policy, clock and delivery are its own records (meta/info.json, metrics.json); its
condition is the revision's name for its delivery (`CONDITIONS`: a recorded word schedule is its speaking condition,
replayed), and who heard its words where the file names it: two recognisers' speaking conditions are rows apart.
The spread is the seeds' standard deviation, numpy's
with ddof 0 (the population's: the paper does not say which), of per-seed values that are each the mean over the
suites of that seed's suite means; a run without --seeds is one seed. Errored episodes are left out of the means,
and counted in every table."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from premover_data.errors import ArtifactError, ConfigError

# the revision's pi0.5 numbers: success %, Wall s (Section 4, Table 2), keyed by the protocol that runs each method
# here: its Premover is the consensus protocol (premover's gate and injection, then consensus-guided execution)
PAPER_TABLE2 = {
    ("libero", "typing"): {"full": (97.6, 16.42), "naive": (71.4, 9.12), "noun": (90.1, 9.24),
                           "consensus": (97.4, 13.69)},
    ("libero", "speaking"): {"full": (97.9, 8.17), "naive": (73.1, 6.87), "noun": (92.5, 6.52),
                             "consensus": (97.6, 7.49)},
    ("vla_arena", "speaking"): {"full": (64.3, 10.37), "naive": (60.7, 8.93), "noun": (63.5, 8.97),
                                "consensus": (63.7, 9.63)},
}
PAPER_SUITE_WALL = {"speaking": {  # Full-prompt's and Premover's Wall per suite, s
    "libero_spatial": {"full": 8.84, "consensus": 7.78}, "libero_object": {"full": 7.31, "consensus": 6.54},
    "libero_goal": {"full": 5.45, "consensus": 5.45}, "libero_10": {"full": 11.07, "consensus": 10.19}}}
PAPER_WAITING = {"speaking": {  # Full-prompt's waiting, % of its Wall, at 150 WPM (Figure 1)
    "libero_spatial": 65.9, "libero_object": 57.5, "libero_goal": 50.0, "libero_10": 45.9}}
CONDITIONS = {"tokens": "tokens", "typing": "typing", "speaking": "speaking", "schedule": "speaking",
              "hypotheses": "hypotheses"}  # a delivery's kind (rollout/delivery.py) -> the table's condition
METHODS = {"full": "Full-prompt", "naive": "Right-away", "noun": "Noun-triggered", "consensus": "Premover",
           "premover": "Premover without consensus"}
SPREAD = ("± the seeds' standard deviation (numpy, ddof 0) of per-seed values, each the mean over the suites of "
          "that seed's means; errored episodes are left out of the means and counted")


@dataclass(frozen=True)
class Run:
    """One rollout folder: its condition, benchmark, suite, who acted, and its Table 1 metrics."""

    folder: Path
    condition: str
    benchmark: str
    suite: str
    policy: str
    metrics: dict
    recogniser: str = ""  # who heard a speaking condition's words, where its file names it (the speech stage's do)

    def seeds(self) -> dict[str, dict]:
        """Each seed's per-protocol table (a run without --seeds: itself, as one seed)."""
        return self.metrics.get("seeds") or {"": self.metrics["protocols"]}


def read_run(folder: Path) -> Run:
    """A finished rollout folder; anything else is one line naming it."""
    folder = Path(folder)
    try:
        metrics = json.loads((folder / "metrics.json").read_text())
        details = json.loads((folder / "meta" / "info.json").read_text())["details"]
        (suite,) = metrics["suites"]
        delivery = details.get("delivery", {"kind": "tokens"})
        return Run(folder, CONDITIONS.get(delivery["kind"], delivery["kind"]), details["benchmark"], suite,
                   details.get("policy", "pi05"), metrics, delivery.get("recogniser", ""))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArtifactError(f"{folder}: not a finished rollout of one suite (metrics.json and meta/info.json): "
                            f"{exc.__class__.__name__} {exc}") from None


def in_order(methods) -> list[str]:
    """The paper's methods in its order (`METHODS`), then the others as they come (metrics.json sorts its keys)."""
    return sorted(methods, key=lambda m: list(METHODS).index(m) if m in METHODS else len(METHODS))


def _spread(values: list[float]) -> tuple[float | None, float | None]:
    return (float(np.mean(values)), float(np.std(values))) if values else (None, None)


def _suite_means(group: list[Run], seeds: list[str], method: str, key: str) -> list[float]:
    """Per seed, the mean over the group's suites of `key` (a seed where a suite lacks it is left out)."""
    values = [[r.seeds()[s].get(method, {}).get(key) for r in group] for s in seeds]
    return [float(np.mean(v)) for v in values if None not in v]


def table2(runs: list[Run]) -> list[dict]:
    """A row per (benchmark, condition, recogniser, method): success and Wall as mean and spread over the seeds of
    the mean over the suites, Relative Wall (its Wall over Full-prompt's), the episodes counted and errored, and the
    paper's. A method's row is over the folders that ran it (the ablations' beside Table 1's, say), a suite each:
    the same suite's method in two folders is one line."""
    rows = []
    for benchmark, condition, recogniser in dict.fromkeys((r.benchmark, r.condition, r.recogniser) for r in runs):
        group = [r for r in runs if (r.benchmark, r.condition, r.recogniser) == (benchmark, condition, recogniser)]
        paper = PAPER_TABLE2.get((benchmark, condition), {})
        mine = []
        for method in in_order(dict.fromkeys(p for r in group for p in r.metrics["protocols"])):
            ran = [r for r in group if method in r.metrics["protocols"]]  # its folders: a suite each
            suites = [r.suite for r in ran]
            if len(set(suites)) < len(suites):
                twice = next(s for s in suites if suites.count(s) > 1)
                raise ArtifactError(f"show tables: {method} of {twice} ({heard({"condition": condition, "recogniser": recogniser})}) is in two folders: "
                                    f"{', '.join(str(r.folder) for r in ran if r.suite == twice)}; give one")
            seeds = sorted(set.intersection(*(set(r.seeds()) for r in ran)))
            success, success_std = _spread(_suite_means(ran, seeds, method, "success"))
            wall, wall_std = _spread(_suite_means(ran, seeds, method, "wall_clock_all_s"))
            theirs = paper.get(method)
            mine.append({"benchmark": benchmark, "condition": condition, "recogniser": recogniser, "method": method,
                         "suites": sorted(suites), "seeds": len(seeds),
                         "episodes": sum(r.metrics["protocols"][method]["episodes"] for r in ran),
                         "errors": sum(r.metrics["protocols"][method]["errors"] for r in ran),
                         "success": success, "success_std": success_std, "wall_s": wall, "wall_s_std": wall_std,
                         "paper_success": theirs[0] / 100 if theirs else None,
                         "paper_wall_s": theirs[1] if theirs else None})
        full = next((m["wall_s"] for m in mine if m["method"] == "full"), None)
        paper_full = paper.get("full")
        for m in mine:
            m["relative_wall"] = m["wall_s"] / full if full and m["wall_s"] is not None else None
            m["paper_relative_wall"] = (m["paper_wall_s"] / paper_full[1] if paper_full and m["paper_wall_s"]
                                        else None)
        rows += mine
    return rows


def suite_walls(runs: list[Run]) -> list[dict]:
    """A row per (condition, suite, method): its Wall, mean and spread over the seeds, and the paper's (speaking)."""
    rows = []
    for run in runs:
        for method in in_order(run.metrics["protocols"]):
            wall, std = _spread([t[method]["wall_clock_all_s"] for t in run.seeds().values()
                                 if t.get(method, {}).get("wall_clock_all_s") is not None])
            paper = PAPER_SUITE_WALL.get(run.condition, {}).get(run.suite, {}).get(method)
            rows.append({"condition": run.condition, "recogniser": run.recogniser, "suite": run.suite,
                         "method": method, "wall_s": wall,
                         "wall_s_std": std, "errors": run.metrics["protocols"][method]["errors"],
                         "paper_wall_s": paper})
    return rows


def waiting_share(runs: list[Run]) -> list[dict]:
    """Figure 1's: per (condition, suite), Full-prompt's waiting for the instruction as a share of its Wall."""
    rows = []
    for run in runs:
        full = run.metrics["protocols"].get("full")
        if full and full["wall_clock_all_s"]:
            rows.append({"condition": run.condition, "recogniser": run.recogniser, "suite": run.suite,
                         "waiting_pct": 100 * full["waiting_s"] / full["wall_clock_all_s"],
                         "paper_waiting_pct": PAPER_WAITING.get(run.condition, {}).get(run.suite)})
    return rows


def _cell(value, std=None, scale: float = 1.0, digits: int = 1, unit: str = "") -> str:
    if value is None:
        return "n/a"
    return f"{scale * value:.{digits}f}" + ("" if std is None else f" ± {scale * std:.{digits}f}") + unit


def heard(row: dict) -> str:
    """A row's condition as the tables name it: with its recogniser, where one heard it."""
    return row["condition"] + (f" ({row['recogniser']})" if row.get("recogniser") else "")


def markdown(tables: dict) -> str:
    lines = [f"Policy: {', '.join(tables['policies'])}. Wall-clock: {'; '.join(tables['wall_clock'])}.", "",
             f"**{tables['title']}** (success and Wall " + SPREAD + "; the paper's pi0.5 beside)", "",
             "| Benchmark | Condition | Method | Suites | Seeds | Episodes | Errored | Success | Wall | Relative Wall "
             "| Paper: success | Wall | Relative Wall |", "|" + "---|" * 13]
    for r in tables["table2"]:
        lines.append(f"| {r['benchmark']} | {heard(r)} | {METHODS.get(r['method'], r['method'])} | "
                     f"{len(r['suites'])} | {r['seeds']} | {r['episodes']} | {r['errors']} | "
                     f"{_cell(r['success'], r['success_std'], 100, unit='%')} | "
                     f"{_cell(r['wall_s'], r['wall_s_std'], digits=2, unit=' s')} | "
                     f"{_cell(r['relative_wall'], digits=3)} | {_cell(r['paper_success'], scale=100, unit='%')} | "
                     f"{_cell(r['paper_wall_s'], digits=2, unit=' s')} | {_cell(r['paper_relative_wall'], digits=3)} |")
    lines += ["", "**Wall per suite** (± the seeds' standard deviation, ddof 0; the paper's: speaking)", "",
              "| Condition | Suite | Method | Wall | Errored | Paper |", "|" + "---|" * 6]
    lines += [f"| {heard(r)} | {r['suite']} | {METHODS.get(r['method'], r['method'])} | "
              f"{_cell(r['wall_s'], r['wall_s_std'], digits=2, unit=' s')} | {r['errors']} | "
              f"{_cell(r['paper_wall_s'], digits=2, unit=' s')} |" for r in tables["suite_walls"]]
    lines += ["", "**Waiting share** (Figure 1: Full-prompt's time waiting for the instruction, % of its Wall; the "
              "paper's: speaking at 150 WPM)", "", "| Condition | Suite | Waiting | Paper |", "|---|---|---|---|"]
    lines += [f"| {heard(r)} | {r['suite']} | {_cell(r['waiting_pct'], unit='%')} | "
              f"{_cell(r['paper_waiting_pct'], unit='%')} |" for r in tables["waiting"]]
    return "\n".join(lines) + "\n"


def picture(tables: dict, path: Path) -> None:
    """Table 2 as bars: success and Wall per method, a panel pair per (benchmark, condition), the seeds' spread as
    error bars, the paper's as black ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import save_png

    groups = list(dict.fromkeys((r["benchmark"], heard(r)) for r in tables["table2"]))
    fig, axes = plt.subplots(len(groups), 2, figsize=(10, 3.2 * len(groups)), squeeze=False)
    for (benchmark, condition), (left, right) in zip(groups, axes):
        rows = [r for r in tables["table2"] if (r["benchmark"], heard(r)) == (benchmark, condition)]
        names = [METHODS.get(r["method"], r["method"]) for r in rows]
        for ax, key, scale, label in ((left, "success", 100, "success (%)"), (right, "wall_s", 1, "Wall (s)")):
            values = [np.nan if r[key] is None else scale * r[key] for r in rows]
            errors = [0.0 if r[f"{key}_std"] is None else scale * r[f"{key}_std"] for r in rows]
            ax.bar(names, values, yerr=errors, color="0.65", capsize=3)
            paper = [(name, scale * r[f"paper_{key}"]) for name, r in zip(names, rows) if r[f"paper_{key}"]]
            if paper:  # a condition or method the paper reports
                ax.scatter(*zip(*paper), marker="_", s=400, color="black", label="paper (pi0.5)")
            ax.set(title=f"{benchmark}, {condition}", ylabel=label)
            ax.tick_params(axis="x", labelsize=8, rotation=20)
        if left.get_legend_handles_labels()[0]:
            left.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_png(fig, path)


def rollout_folders(paths: list[Path]) -> list[Path]:
    """The rollout folders given: each path itself where it holds a report (metrics.json), else the folders under
    it that do, in order (a pipeline's data/table2)."""
    found = []
    for path in map(Path, paths):
        found += [path] if (path / "metrics.json").exists() else sorted(
            p.parent for p in path.rglob("metrics.json") if (p.parent / "meta" / "info.json").exists())
    return found


def write_tables(folders: list[Path], out: Path, title: str = "Table 2", conditions: tuple[str, ...] = ()
                 ) -> list[Path]:
    """tables.json, tables.md and tables.png under `out` from the rollout folders (or folders holding them), those
    of `conditions` alone where given (e.g. speaking: Table 5's), the main table named `title`."""
    from premover_data.io import write_json_atomic, write_text_atomic

    for name in set(conditions) - set(CONDITIONS.values()):
        raise ConfigError(f"--condition {name}: one of {', '.join(dict.fromkeys(CONDITIONS.values()))}")
    runs = [r for r in map(read_run, rollout_folders(folders)) if not conditions or r.condition in conditions]
    if not runs:
        raise ArtifactError(f"show tables: no rollout folder in {', '.join(map(str, folders)) or 'nothing given'}"
                            + (f" of the condition {' or '.join(conditions)}" if conditions else ""))
    tables = {"title": title, "spread": SPREAD, "policies": sorted({r.policy for r in runs}),
              "wall_clock": sorted({r.metrics.get("wall_clock", "") for r in runs} - {""}),
              "folders": [str(r.folder) for r in runs],
              "table2": table2(runs), "suite_walls": suite_walls(runs), "waiting": waiting_share(runs)}
    out = Path(out)
    write_json_atomic(out / "tables.json", tables)
    write_text_atomic(out / "tables.md", markdown(tables))
    picture(tables, out / "tables.png")
    return [out / "tables.json", out / "tables.md", out / "tables.png"]
