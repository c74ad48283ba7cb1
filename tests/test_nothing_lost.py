"""Nothing lost: no command writes into another stage's output (or a folder of the user's, without --force), a bad
option or an input that does not fit is one line (exit 2) before anything is touched, and what the project writes
is valid JSON. Every refusal is checked against the folder's bytes before and after it.

The commands run in this process (`cli.app.main`, as the console script runs it): a refusal comes before any work,
so no subprocess start-up is needed to see its exit code and its line."""

import json
import re
import shutil

import pytest

from premover_data import paths
from premover_data.cli.app import main
from premover_data.errors import EXIT_OK, EXIT_USAGE
from premover_data.io import sha256_file


def tree(folder) -> dict[str, str]:
    """Every file under `folder` (hidden ones included) with its sha256: what "as it was, byte for byte" compares;
    {} for a folder that does not exist."""
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): sha256_file(p) for p in sorted(folder.rglob("*")) if p.is_file()}


def command(capsys, *args) -> tuple[int, list[str]]:
    """Exit code and stderr lines of `premover-data ARGS` run in this process."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as done:
        main([str(a) for a in args])
    return done.value.code or 0, capsys.readouterr().err.strip().splitlines()


@pytest.fixture
def outputs(replayed, prefixes_dir, cached, heads_file, backbone_dir, tmp_path):
    """Copies of each stage's output (the session fixtures stay untouched whatever a regression does), and the
    inputs the commands read."""
    made = {"frames": replayed[1], "prefixes": prefixes_dir, "hidden": cached[1], "heads": heads_file.parent,
            "backbone": backbone_dir}
    copies = {name: shutil.copytree(folder, tmp_path / "copies" / name) for name, folder in made.items()}
    return {**{f"{name}_in": folder for name, folder in made.items()}, **copies, "heads_file": heads_file,
            "tmp": tmp_path}


# (the folder written into, what owns it, the command); {x_in}: a session fixture read as an input
FOREIGN = {
    "prefixes into a cache": ("hidden", "cache-hidden", ["prefixes", "{frames_in}"]),
    "replay into prefixes": ("prefixes", "prefixes", ["replay", "{demo}"]),
    "cache-hidden into heads": ("heads", "train-heads", ["cache-hidden", "{frames_in}", "{prefixes_in}",
                                                         "--checkpoint", "{backbone_in}"]),
    "train-heads into a backbone": ("backbone", "backbone", ["train-heads", "{hidden_in}", "{frames_in}"]),
    "backbone into heads": ("heads", "train-heads", ["backbone"]),
    "evaluate into heads": ("heads", "train-heads", ["evaluate", "{heads_file}", "{hidden_in}", "{frames_in}",
                                                     "{prefixes_in}"]),
    "rollout into frames": ("frames", "replay", ["rollout", "{heads_file}", "--checkpoint", "{backbone_in}"]),
    "speech into frames": ("frames", "replay", ["speech"]),
    "demos into prefixes": ("prefixes", "prefixes", ["demos"]),
}


@pytest.mark.parametrize("case", sorted(FOREIGN))
def test_no_stage_writes_into_another_stages_output_even_with_force(case, outputs, demo_file, capsys):
    target, owner, args = FOREIGN[case]
    names = {**outputs, "demo": demo_file}
    before = tree(outputs[target])
    for force in ([], ["--force"]):
        code, err = command(capsys, *[a.format(**names) for a in args], "--out", outputs[target], *force)
        assert code == EXIT_USAGE and len(err) == 1, err
        assert err[0].startswith(f"error: --out {outputs[target]} is a {owner} output (") and (
            "--force never hands over another stage's output" in err[0]), err
        assert tree(outputs[target]) == before


def test_a_folder_of_the_users_needs_force_and_keeps_its_files(outputs, capsys):
    """Files no stage made refuse the folder; with --force the stage writes beside them and replaces only files of
    its own names (a stale shard of its own kind, a leftover of its own atomic writes)."""
    folder = outputs["tmp"] / "mine"
    (folder / "data").mkdir(parents=True)
    (folder / "notes.txt").write_text("my notes")
    (folder / ".draft.tmp").write_text("not an atomic write's leftover")
    (folder / "data" / "shard-00007.parquet").write_bytes(b"a stale shard of prefixes' name")
    before = tree(folder)
    code, err = command(capsys, "prefixes", outputs["frames_in"], "--out", folder)
    assert code == EXIT_USAGE and err == [
        f"error: --out {folder} holds files no premover-data stage made (e.g. .draft.tmp): choose a new or empty "
        f"folder, or pass --force to write prefixes's files beside them (files of other names are never deleted "
        f"or replaced)"]
    assert tree(folder) == before
    code, err = command(capsys, "prefixes", outputs["frames_in"], "--out", folder, "--force")
    assert code == EXIT_OK, err
    after = tree(folder)
    assert after["notes.txt"] == before["notes.txt"] and after[".draft.tmp"] == before[".draft.tmp"]
    assert "data/shard-00007.parquet" not in after  # its own kind: a shard this run does not plan
    assert {k for k in after if k.startswith("data/")} == {f"data/{k}" for k in tree(outputs["prefixes_in"] / "data")}


def test_a_stage_reruns_in_its_own_folder_finished_or_not_and_nowhere_inside_another(outputs, demo_file, capsys):
    prefixes, hidden = outputs["prefixes"], outputs["hidden"]
    assert command(capsys, "prefixes", outputs["frames_in"], "--out", prefixes)[0] == EXIT_OK  # finished: resumes
    (prefixes / paths.INFO).unlink()  # as a killed run leaves it: its claim in meta/run.json
    before = tree(prefixes)
    code, err = command(capsys, "replay", demo_file, "--out", prefixes)
    assert code == EXIT_USAGE and err[0].startswith(f"error: --out {prefixes} is an unfinished prefixes run's "
                                                    f"folder ({paths.RUN} says so)"), err
    assert tree(prefixes) == before
    assert command(capsys, "prefixes", outputs["frames_in"], "--out", prefixes)[0] == EXIT_OK  # its own: resumed
    assert tree(prefixes) == tree(outputs["prefixes_in"]) | {paths.RUN: tree(prefixes)[paths.RUN]}
    before = tree(hidden)
    code, err = command(capsys, "prefixes", outputs["frames_in"], "--out", hidden / "inside")
    assert code == EXIT_USAGE and err == [f"error: --out {hidden / 'inside'} lies inside {hidden.resolve()}, a "
                                          f"cache-hidden output ({paths.INFO} says so): choose a folder outside it"]
    assert tree(hidden) == before


def test_single_file_outputs_replace_only_their_own_kind(outputs, capsys):
    heads = outputs["heads"]
    before = tree(heads)
    manifest = outputs["tmp"] / "m.yaml"
    manifest.write_text("name: t\nbenchmark: libero\nroot: .\nsplit: {train: [0, 9]}\nfiles: []\n")
    code, err = command(capsys, "verify", manifest, "--out", heads / "config.json")
    assert code == EXIT_USAGE and err == [f"error: --out {heads / 'config.json'} exists and is not a manifest, so it "
                                          f"is not replaced: choose another --out"]
    code, err = command(capsys, "show", "frames", outputs["frames_in"], "--out", heads / "heads.safetensors")
    assert code == EXIT_USAGE and err == [f"error: --out {heads / 'heads.safetensors'}: a picture's name ends in "
                                          f".png"]
    assert tree(heads) == before


# option values refused before anything is read or written: (arguments, the line's words)
BAD_VALUES = {
    "reversed layers": (["cache-hidden", "--layers", "12-6"], "--layers '12-6': 12-6 is a reversed range (write "
                                                              "6-12)"),
    "reversed seeds": (["rollout", "--seeds", "2-0"], "--seeds '2-0': 2-0 is a reversed range (write 0-2)"),
    "reversed episodes": (["rollout", "--episodes", "15,18-16"], "--episodes '15,18-16': 18-16 is a reversed range "
                                                                 "(write 16-18)"),
    "not numbers": (["rollout", "--alpha", "0,x"], "--alpha '0,x': not a list of numbers such as 0,0.1,0.2"),
    "a protocol twice": (["rollout", "--protocol", "full,full"], "--protocol full,full: repeats full (each value "
                                                                 "once)"),
    "an episode twice": (["rollout", "--episodes", "15,15"], "--episodes 15,15: repeats 15 (each value once)"),
    "no episodes": (["rollout", "--clock", "host", "--episodes", ""], "--episodes: empty; give at least one value"),
    "no protocol": (["rollout", "--protocol", ""], "--protocol: empty; give at least one value"),
    "an infinite rate": (["speech", "--wpm", "inf"], "--wpm inf: not a finite number"),
    "an absurd rate": (["speech", "--wpm", "2"], "--wpm 2: a speaking rate from 20 to 500 words a minute"),
    "ray options without ray": (["prefixes", "--ray-address", "127.0.0.1:1"], "--ray-address: options of "
                                                                              "--executor ray, given with "
                                                                              "--executor local"),
}


@pytest.mark.parametrize("case", sorted(BAD_VALUES))
def test_a_bad_value_is_one_line_and_touches_nothing(case, tmp_path, capsys):
    args, words = BAD_VALUES[case]
    code, err = command(capsys, *args, "--out", tmp_path / "out")
    assert code == EXIT_USAGE and len(err) == 1 and err[0].startswith("error: ") and words in err[0], err
    assert not (tmp_path / "out").exists()


def test_inputs_that_do_not_fit_the_run_are_one_line_before_it(outputs, tmp_path, capsys):
    """A typing window beyond --max-window-s, a hypotheses file with a null text, a plan with no jobs: each one line,
    the finished folder rerun as it was."""
    rollout = ["rollout", outputs["heads_file"], "--checkpoint", outputs["backbone_in"], "--policy", "scripted",
               "--episodes", "15", "--out", tmp_path / "rollout"]
    code, err = command(capsys, *rollout, "--delivery", "typing:0.01")
    assert code == EXIT_USAGE and err == [
        "error: --delivery typing:0.01: task 0's instruction would take 96000 s to arrive, beyond --max-window-s "
        "600: check the rate"]
    instruction = "pick up the black bowl between the plate and the ramekin and place it on the plate"
    heard = tmp_path / "hypotheses.json"
    heard.write_text(json.dumps({"instructions": {instruction: {"partials": [{"time": 0.5, "text": None}],
                                                                "final": {"time": 1.0, "text": instruction}}}}))
    code, err = command(capsys, *rollout, "--delivery", f"hypotheses:{heard}")
    assert code == EXIT_USAGE and err == [
        f"error: --delivery hypotheses:{heard}: {instruction!r}: every hypothesis's text must be a string (\"\" when "
        f"nothing was heard)"]
    assert not (tmp_path / "rollout").exists()
    empty = tmp_path / "empty.yaml"
    empty.write_text("name: t\nbenchmark: libero\nroot: .\nsplit: {train: [0, 9]}\nfiles: []\n")
    code, err = command(capsys, "replay", "--manifest", empty, "--out", tmp_path / "frames")
    assert code == EXIT_USAGE and err == ["error: replay: nothing to run (the plan has no jobs): check its inputs "
                                          "and options"]
    assert not (tmp_path / "frames").exists()


def test_every_json_the_stages_wrote_is_valid_json(outputs):
    """No NaN or Infinity (Python's json writes them; no other parser reads them): a metric of no sample is null."""
    from premover_data.io import canonical_json

    def strict(text):
        return json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in a JSON file"))

    assert strict(canonical_json({"a": float("nan"), "b": [float("inf"), 1.5]})) == {"a": None, "b": [None, 1.5]}
    written = [p for name in ("frames_in", "prefixes_in", "hidden_in", "heads_in") for p in
               outputs[name].rglob("*.json")]
    assert len(written) > 10
    for path in written:
        strict(path.read_text())


def test_the_api_checks_a_config_as_the_command_line_does():
    """parameters.check: the same rules whichever way a config is made (Python, a params.yaml, the options)."""
    from premover_data.errors import ConfigError
    from premover_data.stages.rollout import RolloutConfig
    from premover_data.stages.train_heads import TrainConfig

    for config, message in ((lambda: TrainConfig(threads=0), "--threads 0: must be at least 1"),
                            (lambda: TrainConfig(lr=float("nan")), "--lr nan: not a finite number"),
                            (lambda: TrainConfig(epochs=1.5), "--epochs 1.5: not a whole number"),
                            (lambda: RolloutConfig(episodes=()), "--episodes: empty; give at least one value "
                                                                 "(default: 15,16,"),
                            (lambda: RolloutConfig(alpha=(0.2, float("inf"))), "--alpha 0.2,inf: not finite")):
        with pytest.raises(ConfigError, match="^" + re.escape(message)):
            config()
