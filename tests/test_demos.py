import json

import numpy as np

from premover_data.io import sha256_file
from premover_data.sources.demo import read_demos
from tests.factories import SUITE, TASK, make_demo_dir


def test_demos_are_deterministic_for_a_seed(tmp_path):
    small = dict(demos_per_task=1, steps=10)
    first, again = (make_demo_dir(tmp_path / name, **small) for name in ("first", "again"))
    assert sha256_file(again) == sha256_file(first)
    other = make_demo_dir(tmp_path / "other", seed=1, **small)
    assert sha256_file(other) != sha256_file(first)


def test_scripted_policy_approaches_the_manipulated_object(demo_file):
    """The gripper ends the descent close to the bowl: frames show approach and contact, not jitter."""
    import mujoco

    demo = read_demos(demo_file, images=False)[0][0]
    model = mujoco.MjModel.from_xml_string(demo.model_xml)
    data = mujoco.MjData(model)
    bowl = model.body("akita_black_bowl_1_main").id
    grip = model.site("gripper0_grip_site").id

    def distance(k):
        data.qpos[:] = demo.states[k, 1:1 + model.nq]
        mujoco.mj_forward(model, data)
        return np.linalg.norm(data.site_xpos[grip] - data.xpos[bowl])

    n = demo.num_steps
    assert distance(0) > 0.1
    assert distance(int(0.7 * n)) < 0.06
    assert demo.actions[-1, 6] == 1.0 and demo.actions[0, 6] == -1.0


def test_rerun_skips_finished_task(demo_file, tmp_path):
    from premover_data.stages.demos import TaskJob, marker_file, synthesize_task
    from tests.factories import synth_config

    out = tmp_path / "resume"
    first = synthesize_task(TaskJob(SUITE, 0, synth_config(demos_per_task=1, steps=10), out))
    second = synthesize_task(TaskJob(SUITE, 0, synth_config(demos_per_task=1, steps=10), out))
    assert not first["skipped"] and second["skipped"]
    marker = json.loads(marker_file(out, SUITE, TASK).read_text())
    assert marker["sha256"] == first["sha256"] and marker["frames"] == 10
    assert marker["outputs"] == {f"{SUITE}/{TASK}_demo.hdf5": first["bytes"]}
    assert list(out.rglob("*.tmp")) == []
