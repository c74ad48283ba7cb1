"""`show tables`: the revision's tables from rollout folders, checked against values worked out by hand from
episode rows that the rollout's own report (rollout/report.py's write_report) turns into each folder's metrics."""

import json

import pytest

from premover_data.paper import POLICY_HZ

# (suite, seed, protocol, success, wall s, held steps); libero_object's seed 0 also has an errored episode of
# consensus, the protocol that runs the revision's Premover
EPISODES = [
    ("libero_spatial", 0, "full", True, 10.0, 26), ("libero_spatial", 0, "consensus", True, 6.0, 13),
    ("libero_spatial", 1, "full", False, 12.0, 39), ("libero_spatial", 1, "consensus", True, 8.0, 13),
    ("libero_object", 0, "full", True, 14.0, 52), ("libero_object", 0, "consensus", False, 10.0, 26),
    ("libero_object", 1, "full", True, 16.0, 65), ("libero_object", 1, "consensus", True, 12.0, 26),
]


def episode(suite, seed, protocol, success, wall, held, error=None) -> dict:
    return {"suite": suite, "seed": seed, "protocol": protocol, "success": success, "wall_clock_s": wall,
            "held_steps": held, "acting_steps": 10, "commit_step": held, "error": error, "replan_steps": 5,
            "alpha": 1.0 if protocol == "full" else 0.2, "top_k": 10}


def rollout_folder(root, suite: str, condition: str, recogniser: str = "", renamed: dict | None = None):
    """A folder as the rollout leaves it (its report from the episodes' rows, its benchmark and delivery in
    meta/info.json: speaking is the speech stage's word schedule replayed, naming its recogniser where given);
    `renamed`: the protocols it ran instead (old -> new; the others left out)."""
    from premover_data.rollout.report import write_report

    out = root / suite / (condition + recogniser + "".join((renamed or {}).values()))
    (out / "meta").mkdir(parents=True)
    rows = [episode(*e) for e in EPISODES if e[0] == suite]
    if renamed:
        rows = [{**r, "protocol": renamed[r["protocol"]]} for r in rows if r["protocol"] in renamed]
    if suite == "libero_object" and not renamed:
        rows.append(episode(suite, 0, "consensus", False, 99.0, 0, error="SimulatorError: it died"))
    write_report(out, rows, seeded=True, policy=None)
    delivery = {"kind": "schedule", "file": "schedule.json"} if condition == "speaking" else {"kind": condition}
    delivery.update({"recogniser": recogniser} if recogniser else {})
    (out / "meta" / "info.json").write_text(json.dumps({"details": {"benchmark": "libero", "delivery": delivery}}))
    return out


def test_table2_is_the_seeds_spread_of_the_means_over_suites_beside_the_paper(tmp_path):
    from premover_data import api

    for suite in ("libero_spatial", "libero_object"):
        rollout_folder(tmp_path / "table2", suite, "speaking")
    paths = api.show_tables([tmp_path / "table2"], tmp_path / "tables")  # the folders under it, as a pipeline's
    assert [p.name for p in paths] == ["tables.json", "tables.md", "tables.png"]
    tables = json.loads(paths[0].read_text())
    full, premover = tables["table2"]
    # per seed, the mean over the two suites: full's success 1.0 and 0.5, Wall 12 and 14; premover's 0.5 and 1.0,
    # 8 and 10 (the errored episode left out, counted)
    assert (full["method"], full["condition"], full["suites"], full["seeds"], premover["method"]) == (
        "full", "speaking", ["libero_object", "libero_spatial"], 2, "consensus")
    assert (full["success"], full["success_std"], full["wall_s"], full["wall_s_std"]) == (0.75, 0.25, 13.0, 1.0)
    assert (premover["success"], premover["success_std"], premover["wall_s"], premover["wall_s_std"]) == (
        0.75, 0.25, 9.0, 1.0)
    assert (full["episodes"], full["errors"], premover["episodes"], premover["errors"]) == (4, 0, 4, 1)
    assert premover["relative_wall"] == pytest.approx(9 / 13) and full["relative_wall"] == 1.0
    assert (premover["paper_success"], premover["paper_wall_s"]) == (0.976, 7.49)
    assert premover["paper_relative_wall"] == pytest.approx(7.49 / 8.17)
    walls = {(r["suite"], r["method"]): r for r in tables["suite_walls"]}
    assert (walls["libero_object", "full"]["wall_s"], walls["libero_object", "full"]["wall_s_std"]) == (15.0, 1.0)
    assert walls["libero_object", "consensus"]["errors"] == 1 and walls["libero_spatial", "full"]["paper_wall_s"] == 8.84
    waiting = {r["suite"]: r for r in tables["waiting"]}
    assert waiting["libero_spatial"]["waiting_pct"] == pytest.approx(100 * (26 + 39) / 2 / POLICY_HZ / 11.0)
    assert waiting["libero_spatial"]["paper_waiting_pct"] == 65.9
    text = paths[1].read_text()
    assert ("| libero | speaking | Premover | 2 | 2 | 4 | 1 | 75.0 ± 25.0% | 9.00 ± 1.00 s | 0.692 | 97.6% | 7.49 s"
            in text)
    assert "ddof 0" in text and "errored episodes are left out of the means and counted" in text
    assert paths[2].stat().st_size > 10_000


def test_two_recognisers_speaking_conditions_are_rows_apart_each_beside_the_papers(tmp_path):
    """The speaking condition heard by pocketsphinx and by faster-whisper (the names their schedule files gave the
    rollouts): a Table 2 row group each, never one mean of both, each beside the paper's speaking row."""
    from premover_data import api

    for recogniser in ("pocketsphinx", "faster-whisper"):
        rollout_folder(tmp_path / "table2", "libero_spatial", "speaking", recogniser)
    tables = json.loads(api.show_tables([tmp_path / "table2"], tmp_path / "tables")[0].read_text())
    assert [(r["recogniser"], r["method"], r["success"], r["wall_s"], r["paper_wall_s"]) for r in tables["table2"]] == [
        (heard, method, success, wall, paper) for heard in ("faster-whisper", "pocketsphinx")
        for method, success, wall, paper in (("full", 0.5, 11.0, 8.17), ("consensus", 1.0, 7.0, 7.49))]
    text = (tmp_path / "tables" / "tables.md").read_text()
    assert "| libero | speaking (pocketsphinx) | Premover | 1 | 2 | 2 | 0 | 100.0 ± 0.0% | 7.00 ± 1.00 s |" in text
    assert "| speaking (faster-whisper) | libero_spatial | Full-prompt | 11.00 ± 1.00 s |" in text


def test_an_ablations_folder_joins_table_1s_and_a_method_run_twice_is_one_line(tmp_path):
    """Table 3's way: libero_spatial's Table 1 folder (full, consensus) and its ablations' folder (gate alone) give
    one table, gate's row over its own folder, its Relative Wall against Table 1's Full-prompt; `--condition` keeps
    a condition's folders alone, an unknown one is one line, and consensus of one suite from two folders is too."""
    from premover_data import api
    from premover_data.errors import ArtifactError, ConfigError

    rollout_folder(tmp_path / "runs", "libero_spatial", "tokens")
    rollout_folder(tmp_path / "runs", "libero_spatial", "tokens", renamed={"consensus": "gate"})
    rollout_folder(tmp_path / "runs", "libero_object", "typing")
    paths = api.show_tables([tmp_path / "runs"], tmp_path / "t3", title="Table 3", conditions=("tokens",))
    tables = json.loads(paths[0].read_text())
    assert [(r["condition"], r["method"], r["suites"], r["success"], r["wall_s"]) for r in tables["table2"]] == [
        ("tokens", "full", ["libero_spatial"], 0.5, 11.0), ("tokens", "consensus", ["libero_spatial"], 1.0, 7.0),
        ("tokens", "gate", ["libero_spatial"], 1.0, 7.0)]
    assert tables["table2"][2]["relative_wall"] == pytest.approx(7 / 11)
    assert "**Table 3** (success and Wall" in paths[1].read_text()
    with pytest.raises(ConfigError, match=r"^--condition speakin: one of tokens, typing, speaking, hypotheses$"):
        api.show_tables([tmp_path / "runs"], tmp_path / "bad", conditions=("speakin",))
    rollout_folder(tmp_path / "runs", "libero_spatial", "tokens", renamed={"consensus": "consensus"})
    with pytest.raises(ArtifactError, match=r"^show tables: consensus of libero_spatial \(tokens\) is in two "
                                            r"folders: .*/tokens, .*/tokensconsensus; give one$"):
        api.show_tables([tmp_path / "runs"], tmp_path / "bad")


def test_a_condition_the_paper_does_not_report_has_no_paper_numbers(tmp_path):
    from premover_data import api

    tables = json.loads(api.show_tables([rollout_folder(tmp_path, "libero_spatial", "tokens")], tmp_path)[0]
                        .read_text())
    assert [(r["condition"], r["paper_success"], r["paper_wall_s"]) for r in tables["table2"]] == [
        ("tokens", None, None), ("tokens", None, None)]
    assert tables["waiting"][0]["paper_waiting_pct"] is None and (tmp_path / "tables.png").stat().st_size > 5_000


def test_a_folder_that_is_not_a_finished_rollout_is_one_line(tmp_path):
    from premover_data.errors import ArtifactError
    from premover_data.tables import read_run

    (tmp_path / "typing").mkdir()
    with pytest.raises(ArtifactError, match=r"^.*typing: not a finished rollout of one suite \(metrics.json and "
                                            r"meta/info.json\): FileNotFoundError"):
        read_run(tmp_path / "typing")
