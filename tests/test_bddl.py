
import pytest

from premover_data.sources import libero as libero_source
from premover_data.benchmarks import policy_instruction
from premover_data.sources.bddl import instruction_from_task_name, parse_bddl, read_bddl
from premover_data.sources.vla_arena import default_tasks_root, task_bddl_files


def libero_bddl(suite, task):
    return read_bddl(libero_source.bddl_path(suite, task))


def test_spatial_task_parsed():
    spec = libero_bddl("libero_spatial",
                       "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate")
    assert spec.objects["akita_black_bowl_1"] == "akita_black_bowl"
    assert spec.objects["glazed_rim_porcelain_ramekin_1"] == "glazed_rim_porcelain_ramekin"
    assert spec.fixtures == {"main_table": "table", "wooden_cabinet_1": "wooden_cabinet", "flat_stove_1": "flat_stove"}
    assert spec.obj_of_interest == ("akita_black_bowl_1", "plate_1")
    assert spec.targets == ("akita_black_bowl_1", "plate_1")
    assert spec.manipulated == "akita_black_bowl_1"
    assert ("on", "akita_black_bowl_1", "plate_1") in spec.goal
    assert not spec.has_cost


def test_region_maps_to_its_fixture():
    spec = libero_bddl("libero_goal", "open_the_middle_drawer_of_the_cabinet")
    assert spec.obj_of_interest == ("wooden_cabinet_1_middle_region",)
    assert spec.targets == ("wooden_cabinet_1",)
    assert spec.manipulated == "wooden_cabinet_1"


def test_manipulated_is_the_placed_object_not_the_first_goal():
    spec = libero_bddl("libero_10", "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it")
    assert spec.goal[0] == ("turnon", "flat_stove_1")
    assert spec.manipulated == "moka_pot_1"
    assert spec.targets == ("moka_pot_1", "flat_stove_1")


def test_instruction_from_task_name_matches_libero_for_every_packaged_task():
    from libero.libero.benchmark import grab_language_from_filename

    files = sorted((libero_source.package_root() / "bddl_files").rglob("*.bddl"))
    assert len(files) > 500
    for f in files:
        assert instruction_from_task_name(f.name) == grab_language_from_filename(f.name), f.name
    assert instruction_from_task_name("KITCHEN_SCENE10_put_the_butter_at_the_back_in_the_top_drawer_of_the_cabinet"
                                      "_and_close_it_demo.hdf5") == \
        "put the butter at the back in the top drawer of the cabinet and close it"


def test_every_vla_arena_task_parses_with_cost_and_targets():
    root = default_tasks_root()
    files = task_bddl_files(root)
    assert len(files) == 170
    for f in files:
        spec = read_bddl(f)
        assert spec.language and spec.targets, f
        assert spec.manipulated in spec.instances, f
    slip = read_bddl(root / "bddl_files/generalization_task_workflows/level_2/pick_up_the_mug_and_place_it_on_the_bowl.bddl")
    assert slip.unresolved_targets == ("mug_1",)
    assert slip.manipulated == "green_mug_1"
    assert policy_instruction("vla_arena", "pick_up_the_mug_and_place_it_on_the_bowl", slip.language) == \
        "Pick up the mug and place it on the bowl"


@pytest.mark.parametrize("text, message", [
    ("(define (problem x) (:objects a - b))", "no (:language"),
    ("(define (problem x) (:language hi) (:objects a - b) (:obj_of_interest a)", "unbalanced"),
    ("(foo)", "not a BDDL file"),
])
def test_malformed_bddl_raises_with_reason(text, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        parse_bddl(text)
