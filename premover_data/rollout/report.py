"""The rollout's report: Table 1 (the paper's layout: success, wall-clock time over all and over successful
episodes, in seconds and as % of full), the calibration sweep (App. A) and their pictures, from the episodes' rows
(schema.ROLLOUT_EPISODES).

Errored episodes (the simulator or the policy raised) are counted apart: they say nothing about a protocol, so they
enter neither the success rate nor a wall-clock mean. A gated protocol's never-committed episodes (readiness below
tau to the end of the horizon, rollout/clock.py) are counted in their own column; they stay in the means, as the
paper's timeouts do.

Where the instruction arrived as a streaming recogniser's hypotheses (`--delivery hypotheses:FILE`), each
protocol also counts its episodes that committed on a hypothesis the recogniser later revised, and their success
beside the others' (beyond the paper: acting on a prefix that can still change).
"""

from __future__ import annotations

import json
from pathlib import Path

from premover_data.errors import ConfigError
from premover_data.paper import PAPER_ALPHA, POLICY_HZ
from premover_data.rollout.clock import Protocol
from premover_data.rollout.hostclock import MEASURED_WALL, SIMULATED_WALL

PROTOCOLS = tuple(Protocol)


def table1(rows: list[dict]) -> dict:
    """Per protocol: success rate, mean wall-clock time over all and over successful episodes, and each as a
    percentage of the full-prompt protocol's (the paper's Table 1), over the episodes that ran; errored and
    never-committed episodes counted."""
    import numpy as np

    measured = any("measured_wall_s" in r for r in rows)  # the host clock's (rollout/hostclock.py)
    heard = any("commit_revised" in r for r in rows)  # a recogniser's hypotheses (schema.HEARD)

    def mean(values):
        return float(np.mean(values)) if values else None

    out = {}
    for protocol in [p for p in PROTOCOLS if any(r["protocol"] == p for r in rows)]:
        mine = [r for r in rows if r["protocol"] == protocol]
        ran = [r for r in mine if r["error"] is None]
        wall = [r["measured_wall_s" if measured else "wall_clock_s"] for r in ran]
        out[protocol] = {"episodes": len(ran), "errors": len(mine) - len(ran),
                         "never_committed": sum(r["commit_step"] < 0 for r in ran),
                         "success": mean([r["success"] for r in ran]),
                         "wall_clock_all_s": mean(wall),
                         "wall_clock_succ_s": mean([w for w, r in zip(wall, ran) if r["success"]]),
                         "acting_steps_mean": mean([r["acting_steps"] for r in ran]),
                         # the revision's Figure 1: wall-clock split into waiting (held steps) and acting
                         "waiting_s": mean([r["waiting_s"] if measured else r["held_steps"] / POLICY_HZ for r in ran]),
                         "acting_s": mean([r["acting_s"] if measured else r["acting_steps"] / POLICY_HZ for r in ran])}
        if heard:
            revised = [r for r in ran if r["commit_revised"]]
            kept = [r for r in ran if r["commit_step"] >= 0 and not r["commit_revised"]]
            out[protocol].update(revised_commits=len(revised), revised_success=mean([r["success"] for r in revised]),
                                 unrevised_success=mean([r["success"] for r in kept]))
    full = out.get(Protocol.full, {})

    def pct(m, key):
        return 100 * m[key] / full[key] if full.get(key) and m[key] is not None else None

    for m in out.values():
        m["wall_clock_all_pct_of_full"] = pct(m, "wall_clock_all_s")
        m["wall_clock_succ_pct_of_full"] = pct(m, "wall_clock_succ_s")
    return {"protocols": out, "suites": sorted({r["suite"] for r in rows}),
            "wall_clock": MEASURED_WALL if measured else SIMULATED_WALL}


SEEDED = ("success", "wall_clock_all_s", "wall_clock_succ_s")  # what a seeded table gives the seeds' spread of


def seeded_table1(rows: list[dict]) -> dict:
    """Table 1 under several evaluation seeds (the revision's layout): `table1` over every episode (with equal
    episodes per seed, its means are the means of the seeds' means), each of SEEDED's seed-level standard deviation
    (numpy's, ddof 0) as `<key>_std`, and every seed's own table under `seeds`."""
    import numpy as np

    seeds = sorted({r["seed"] for r in rows})
    per_seed = {s: table1([r for r in rows if r["seed"] == s])["protocols"] for s in seeds}
    out = table1(rows)
    for protocol, m in out["protocols"].items():
        for key in SEEDED:
            values = [per_seed[s][protocol][key] for s in seeds if per_seed[s].get(protocol, {}).get(key) is not None]
            m[f"{key}_std"] = float(np.std(values)) if values else None
    out["seeds"] = {str(s): per_seed[s] for s in seeds}
    return out


def calibration(rows: list[dict]) -> dict:
    """Per protocol run at more than one (alpha, K): each setting's success and wall-clock over its episodes, and
    the chosen one, the paper's rule (App. A): the highest mean success; ties go to the shorter mean wall-clock,
    then to the lower alpha and K. A sweep whose settings all score the same success separates nothing: it keeps
    the paper's alpha (the swept value nearest it) and says so in `tied`."""
    import numpy as np

    out = {}
    for protocol in PROTOCOLS:
        mine = [r for r in rows if r["protocol"] == protocol and r["error"] is None]
        keys = sorted({(round(r["alpha"], 6), r["top_k"]) for r in mine})
        if len(keys) < 2:
            continue
        settings = []
        for alpha, top_k in keys:
            group = [r for r in mine if (round(r["alpha"], 6), r["top_k"]) == (alpha, top_k)]
            settings.append({"alpha": alpha, "top_k": top_k, "episodes": len(group),
                             "success": float(np.mean([r["success"] for r in group])),
                             "wall_clock_all_s": float(np.mean([r["wall_clock_s"] for r in group]))})
        entry = {"settings": settings}
        if len({m["success"] for m in settings}) == 1:
            best = min(settings, key=lambda m: (round(abs(m["alpha"] - PAPER_ALPHA), 6), m["alpha"], m["top_k"]))
            entry["tied"] = (f"every setting scored {settings[0]['success']:.0%} success over its episodes: the sweep "
                             f"cannot separate them; kept the paper's alpha {PAPER_ALPHA:g} (alpha {best['alpha']:g}, "
                             f"K {best['top_k']})")
        else:
            best = max(settings, key=lambda m: (m["success"], -m["wall_clock_all_s"], -m["alpha"], -m["top_k"]))
        out[protocol] = {**entry, "chosen": {"alpha": best["alpha"], "top_k": best["top_k"]}}
    return out


def calibrated(path: Path) -> dict:
    """The chosen alpha and K of a calibration sweep (its premover protocol's, else its only protocol's)."""
    try:
        sweep = json.loads(path.read_text())
        protocol = "premover" if "premover" in sweep else next(iter(sweep))
        chosen = sweep[protocol]["chosen"]
        return {"alpha": float(chosen["alpha"]), "top_k": int(chosen["top_k"])}
    except (OSError, json.JSONDecodeError, StopIteration, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"--calibration {path}: not a rollout calibration.json with a chosen setting "
                          f"({exc.__class__.__name__})") from None


def chosen_rows(rows: list[dict], sweep: dict) -> list[dict]:
    """The rows Table 1 reports: a swept protocol's at its chosen setting only."""
    def keep(r):
        chosen = sweep.get(r["protocol"], {}).get("chosen")
        return chosen is None or (round(r["alpha"], 6), r["top_k"]) == (chosen["alpha"], chosen["top_k"])

    return [r for r in rows if keep(r)]


def calibration_png(sweep: dict, path: Path) -> None:
    """Success (solid) and wall-clock time (dashed, right axis) against alpha (against K when only K was swept),
    one line per protocol and other setting, the chosen setting circled: the paper's floor-scale figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import save_png

    fig, ax = plt.subplots(figsize=(6.4, 4))
    clock = ax.twinx()
    for protocol, c in sweep.items():
        x_key, line_key = (("alpha", "top_k") if len({m["alpha"] for m in c["settings"]}) > 1
                           else ("top_k", "alpha"))
        for value in sorted({m[line_key] for m in c["settings"]}):
            line = sorted((m for m in c["settings"] if m[line_key] == value), key=lambda m: m[x_key])
            x = [m[x_key] for m in line]
            label = f"{protocol}, {'K' if line_key == 'top_k' else 'alpha'}={value:g}"
            drawn = ax.plot(x, [100 * m["success"] for m in line], "o-", label=label)
            clock.plot(x, [m["wall_clock_all_s"] for m in line], "--", color=drawn[0].get_color(), alpha=0.6)
        chosen = c["chosen"]
        best = next(m for m in c["settings"] if (m["alpha"], m["top_k"]) == (chosen["alpha"], chosen["top_k"]))
        ax.plot([best[x_key]], [100 * best["success"]], "o", markersize=14, fillstyle="none", color="black")
        ax.set_xlabel("floor scale alpha (1: no injection)" if x_key == "alpha" else "K of the readiness score")
    ax.set_ylabel("success (%), solid")
    clock.set_ylabel("wall-clock (s), dashed")
    ax.set_ylim(-2, 102)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("calibration: the chosen setting circled")
    save_png(fig, path)


def table_rows(metrics: dict) -> list[list[str]]:
    """Table 1's cells; a seeded table's success and wall-clock as mean +/- the seeds' standard deviation."""
    def fmt(value, unit="", std=None, scale=1.0):
        if value is None:
            return "n/a"
        return f"{scale * value:.1f}" + ("" if std is None else f" ± {scale * std:.1f}") + unit

    heard = tells_revisions(metrics)
    return [[p, str(m["episodes"]), fmt(m["success"], "%", m.get("success_std"), 100.0),
             fmt(m["wall_clock_all_s"], " s", m.get("wall_clock_all_s_std")), fmt(m["wall_clock_all_pct_of_full"], "%"),
             fmt(m["wall_clock_succ_s"], " s", m.get("wall_clock_succ_s_std")),
             fmt(m["wall_clock_succ_pct_of_full"], "%"), str(m["never_committed"]), str(m["errors"]),
             *([str(m["revised_commits"]), fmt(m["revised_success"], "%", scale=100.0),
                fmt(m["unrevised_success"], "%", scale=100.0)] if heard else [])]
            for p, m in metrics["protocols"].items()]


HEADER = ["Protocol", "Episodes", "Success", "Wall-Clock (All)", "% of full", "Wall-Clock (Succ.)", "% of full",
          "Never committed", "Errors"]
HEARD_HEADER = ["Committed on a revised word", "Their success", "Others' success"]  # the hypotheses delivery's


def tells_revisions(metrics: dict) -> bool:
    """Whether the table counts commits on a revised word: the prompt was a recogniser's hypotheses."""
    return any("revised_commits" in m for m in metrics["protocols"].values())


def header(metrics: dict) -> list[str]:
    return HEADER + HEARD_HEADER * tells_revisions(metrics)


def markdown(metrics: dict) -> str:
    lines = ["| " + " | ".join(header(metrics)) + " |", "|" + "---|" * len(header(metrics))]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(metrics)]
    caption = [f"{line}." for line in captions(metrics)]
    return "\n".join(caption + [""] * bool(caption) + lines) + "\n"


def captions(metrics: dict) -> list[str]:
    """What the stage adds above its table: the policy when it is not pi05, the replan interval."""
    out = [f"Policy: {metrics['policy']}"] if "policy" in metrics else []
    if metrics.get("replan_steps"):
        out.append(f"Replan interval (actions executed per chunk): {', '.join(map(str, metrics['replan_steps']))}")
    if metrics.get("wall_clock"):
        period = ", ".join(f"{p * 1000:.1f} ms" for p in metrics.get("period_s", []))
        out.append(f"Wall-clock: {metrics['wall_clock']}" + (f"; idle control period {period}" if period else ""))
    if tells_revisions(metrics):
        out.append("Prompt: the recogniser's hypothesis at each check; committed on a revised word: the final "
                   "hypothesis does not begin with the words committed on")
    return out


def table_png(metrics: dict, path: Path) -> None:
    """The same table as a picture (deterministic bytes: no timestamp in the PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import save_png

    rows = table_rows(metrics)
    fig, ax = plt.subplots(figsize=(max(10.0, 1.1 * len(header(metrics))), 0.5 + 0.35 * (len(rows) + 1)))
    ax.axis("off")
    ax.table(cellText=rows, colLabels=header(metrics), loc="center", cellLoc="center")
    if captions(metrics):
        ax.set_title("\n".join(captions(metrics)), fontsize=9)
    save_png(fig, path)


def split_png(metrics: dict, path: Path) -> None:
    """The revision's Figure 1 for this run: each protocol's mean wall-clock split into waiting for the instruction
    (held steps) and acting, stacked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import save_png

    ran = {p: m for p, m in metrics["protocols"].items() if m["episodes"]}
    fig, ax = plt.subplots(figsize=(7, 0.8 + 0.45 * len(ran)))
    names = list(ran)[::-1]
    waiting = [ran[p]["waiting_s"] for p in names]
    ax.barh(names, waiting, color="0.7", label="waiting for the instruction")
    ax.barh(names, [ran[p]["acting_s"] for p in names], left=waiting, color="tab:blue", label="acting")
    ax.set_xlabel("mean wall-clock per episode (s)")
    ax.set_title("\n".join(["Wall-clock: waiting and acting", *captions(metrics)]), fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    save_png(fig, path)


def write_report(out: Path, rows: list[dict], seeded: bool, policy: str | None) -> tuple[dict, dict]:
    """The stage's report files from its episodes' rows: a calibration sweep's (calibration.json, its DVC plot and
    picture) where one ran, metrics.json, table.md, table.png and split.png; (metrics, sweep). `policy`: who acted
    when it was not pi05, said above the table."""
    from premover_data.io import write_json_atomic, write_text_atomic

    sweep = calibration(rows)
    if sweep:
        write_json_atomic(out / "calibration.json", sweep)
        write_json_atomic(out / "plots" / "calibration.json",  # the curve as DVC plots reads it
                          [{"protocol": p, **m} for p, c in sweep.items() for m in c["settings"]])
        calibration_png(sweep, out / "calibration.png")
    metrics = (seeded_table1 if seeded else table1)(chosen_rows(rows, sweep))
    metrics["calibration"] = {p: c["chosen"] for p, c in sweep.items()}
    metrics["replan_steps"] = sorted({r["replan_steps"] for r in rows})  # actions per chunk, in the table too
    if any("period_s" in r for r in rows):
        metrics["period_s"] = sorted({r["period_s"] for r in rows})  # the measured clock's calibrated period
    if policy:
        metrics["policy"] = policy
    write_json_atomic(out / "metrics.json", metrics)
    write_text_atomic(out / "table.md", markdown(metrics))
    table_png(metrics, out / "table.png")
    split_png(metrics, out / "split.png")
    return metrics, sweep
