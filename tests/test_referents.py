import warnings

import pytest
import yaml

from premover_data.language.referents import (ALIASES_FILE, DESTINATIONS, VERBS, ReferentWarning, find_referent,
                                              normalize_words, rule_phrases, task_referents)
from premover_data.sources import libero as libero_source
from premover_data.benchmarks import policy_instruction
from premover_data.sources.bddl import read_bddl
from premover_data.sources.vla_arena import default_tasks_root, task_bddl_files

MAIN_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")

# (suite, task, {target instance: the words naming it}, emergence in words)
EXPECTED = [
    ("libero_spatial", "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate",
     {"akita_black_bowl_1": "black bowl", "plate_1": "plate"}, 5),
    ("libero_object", "pick_up_the_alphabet_soup_and_place_it_in_the_basket",
     {"alphabet_soup_1": "alphabet soup", "basket_1": "basket"}, 5),
    ("libero_goal", "open_the_middle_drawer_of_the_cabinet", {"wooden_cabinet_1": "middle drawer"}, 4),
    ("libero_goal", "put_the_wine_bottle_on_top_of_the_cabinet",
     {"wine_bottle_1": "wine bottle", "wooden_cabinet_1": "cabinet"}, 4),
    ("libero_goal", "turn_on_the_stove", {"flat_stove_1": "stove"}, 4),
    ("libero_goal", "open_the_top_drawer_and_put_the_bowl_inside",
     {"wooden_cabinet_1": "top drawer", "akita_black_bowl_1": "bowl"}, 8),
    ("libero_10", "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it",
     {"moka_pot_1": "moka pot", "flat_stove_1": "stove"}, 9),
    ("libero_10", "KITCHEN_SCENE4_put_the_black_bowl_in_the_bottom_drawer_of_the_cabinet_and_close_it",
     {"akita_black_bowl_1": "black bowl", "white_cabinet_1": "bottom drawer"}, 4),
    ("libero_10", "LIVING_ROOM_SCENE5_put_the_white_mug_on_the_left_plate_and_put_the_yellow_and_white_mug_on_the_right_plate",
     {"porcelain_mug_1": "white mug", "white_yellow_mug_1": "yellow and white mug"}, 4),
    ("libero_10", "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy",
     {"black_book_1": "book", "desk_caddy_1": "caddy"}, 4),
    ("libero_10", "LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket",
     {"cream_cheese_1": "cream cheese box", "butter_1": "butter", "basket_1": "basket"}, 6),
    ("libero_90", "KITCHEN_SCENE10_put_the_butter_at_the_back_in_the_top_drawer_of_the_cabinet_and_close_it",
     {"butter_2": "butter", "wooden_cabinet_1": "top drawer"}, 3),
]


@pytest.mark.parametrize("suite, task, words, emergence", EXPECTED, ids=[e[1][:40] for e in EXPECTED])
def test_expected_referents(suite, task, words, emergence):
    spec = read_bddl(libero_source.bddl_path(suite, task))
    instruction = policy_instruction("libero", task, spec.language)
    refs = task_referents(instruction, list(spec.targets), spec.manipulated, task)
    assert refs.status == "manipulated"
    for instance, expected in words.items():
        assert instance in refs.referents, (instance, list(refs.referents))
        assert " ".join(refs.referents[instance].words(instruction)) == expected
    assert refs.emergence == emergence
    assert " ".join(instruction.split()[:emergence]).endswith(words[spec.manipulated].split()[-1])


def test_normalisation_plural_articles_hyphens():
    assert normalize_words("Put both moka-pots, then the Tomatoes.") == ["put", "both", "moka", "pot", "then",
                                                                         "the", "tomato"]
    ref = find_referent("put both moka pots on the stove", "moka_pot_1")
    assert (ref.start, ref.end) == (2, 4)


def test_rule_for_unseen_categories():
    assert rule_phrases("red_coffee_mug") == ["red coffee mug", "coffee mug", "mug"]
    assert rule_phrases("rotated_toy_motorbike_x") == ["toy motorbike", "motorbike"]
    ref = find_referent("grab the shiny teal kettles now", "teal_kettle_3")
    assert ref is not None and ref.words("grab the shiny teal kettles now") == ["teal", "kettles"]


def test_missing_referent_warns_and_falls_back():
    with pytest.warns(ReferentWarning, match="no words of the instruction name any target"):
        refs = task_referents("do the thing now", ["plate_1"], "akita_black_bowl_1", "some_task")
    assert refs.status == "fallback" and refs.emergence == 4 and not refs.found


def test_alias_table_covers_every_category():
    table = yaml.safe_load(ALIASES_FILE.read_text())
    files = sorted((libero_source.package_root() / "bddl_files").rglob("*.bddl"))
    root = default_tasks_root()
    if root is not None:
        files += task_bddl_files(root)
    categories = {c for f in files for c in read_bddl(f).instances.values()}
    assert len(categories) > 100
    assert sorted(categories - set(table)) == []
    assert all(table[c] for c in categories)


def all_tasks():
    for f in sorted((libero_source.package_root() / "bddl_files").rglob("*.bddl")):
        yield "libero", f.parent.name, f
    root = default_tasks_root()
    if root is not None:
        for f in task_bddl_files(root):
            yield "vla_arena", f"{f.parent.parent.name}/{f.parent.name}", f


def test_every_task_processed_and_main_suites_name_the_manipulated_object():
    statuses = {}
    for benchmark, suite, f in all_tasks():
        spec = read_bddl(f)
        instruction = policy_instruction(benchmark, f.stem, spec.language)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ReferentWarning)
            refs = task_referents(instruction, list(spec.targets), spec.manipulated, f.stem)
        assert 1 <= refs.emergence <= refs.num_words
        statuses[(benchmark, suite, f.stem)] = refs.status
    main = {k: v for k, v in statuses.items() if k[0] == "vla_arena" or k[1] in MAIN_SUITES}
    assert len(main) == 130 + 170 and set(main.values()) == {"manipulated"}
    # LIBERO-PRO's perturbed suites change words but not goals; a referent is still found for all but
    # libero_study_table (truncated file names) and one task whose instruction names no target at all
    fallback = sorted(k[1:] for k, v in statuses.items() if v == "fallback")
    assert [s for s, _ in fallback] == ["libero_goal_task"] + ["libero_study_table"] * 5


# (suite, task, words where the target is named, where it is identified, the identifying words): checked by hand
IDENTIFIED = [
    ("libero_spatial", 0, 5, 11, "between the plate and the ramekin"),
    ("libero_spatial", 1, 5, 9, "next to the ramekin"),
    ("libero_spatial", 2, 5, 8, "from table center"),
    ("libero_spatial", 4, 5, 13, "in the top drawer of the wooden cabinet"),
    ("libero_object", 0, 5, 5, ""),  # the alphabet soup: no other alphabet soup in the scene
    ("libero_goal", 1, 3, 3, ""),  # one bowl
    ("libero_10", 8, 4, 4, ""),  # "put both moka pots": both are meant, and a placement's phrase is its destination
    ("libero_90", None, 3, 6, "at the back"),  # put the butter at the back | in the top drawer of the cabinet
]


def identified_refs(benchmark, f):
    spec = read_bddl(f)
    instruction = policy_instruction(benchmark, f.stem, spec.language)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferentWarning)
        return instruction, task_referents(instruction, list(spec.targets), spec.manipulated, f.stem, spec.instances)


@pytest.mark.parametrize("suite, index, named, identified, words", IDENTIFIED)
def test_where_the_target_is_identified(suite, index, named, identified, words):
    tasks = libero_source.suite_tasks(suite)
    task = tasks[index] if index is not None else next(
        t for t in tasks if t.endswith("put_the_butter_at_the_back_in_the_top_drawer_of_the_cabinet_and_close_it"))
    instruction, refs = identified_refs("libero", libero_source.bddl_path(suite, task))
    assert (refs.emergence, refs.identified) == (named, identified)
    assert " ".join(instruction.split()[named:identified]) == words
    assert (refs.turns("named"), refs.turns("identified")) == (named, identified)


def test_identified_on_every_libero_and_vla_arena_level_1_task():
    """Structure, for all: identified is never before named; it moves only with look-alikes in the scene; and it
    ends where the next verb phrase begins or the instruction ends."""
    checked = moved = 0
    for benchmark, suite, f in all_tasks():
        if benchmark == "libero" and suite not in MAIN_SUITES or benchmark == "vla_arena" and f.parent.name != "level_1":
            continue
        instruction, refs = identified_refs(benchmark, f)
        words = [w.lower().strip(",") for w in instruction.split()]
        assert refs.emergence <= refs.identified <= refs.num_words
        if not refs.lookalikes:
            assert refs.identified == refs.emergence
        elif refs.identified > refs.emergence:
            moved += 1
            after = words[refs.identified:refs.identified + 2]
            assert after == [] or after[0] in VERBS or after[0] in DESTINATIONS or (
                after[0] == "and" and after[1] in VERBS), (f.stem, after)
        checked += 1
    assert checked == 130 + 55 and moved >= 20


def test_a_paraphrase_names_the_target_through_the_alias_table():
    """"white mug" is porcelain_mug's alias; with a second porcelain mug the target is identified at "left"; with
    none it is identified where it is named."""
    scene = {"porcelain_mug_1": "porcelain_mug", "porcelain_mug_2": "porcelain_mug", "plate_1": "plate"}
    instruction = "grab the white mugs on the left, then set it on the plate"
    refs = task_referents(instruction, ["porcelain_mug_1", "plate_1"], "porcelain_mug_1", scene=scene)
    assert (refs.emergence, refs.identified, refs.lookalikes) == (4, 7, ("porcelain_mug_2",))
    assert instruction.split()[refs.identified - 1] == "left,"
    alone = task_referents(instruction, ["porcelain_mug_1", "plate_1"], "porcelain_mug_1",
                           scene={k: v for k, v in scene.items() if k != "porcelain_mug_2"})
    assert (alone.emergence, alone.identified, alone.lookalikes) == (4, 4, ())
