"""One declaration per parameter: every config field is an option of its command with the field's default and help,
and `--params FILE:SECTION` gives a params.yaml section as the defaults of those options (the DVC stages' way)."""

from __future__ import annotations

import re
import shlex
from dataclasses import MISSING, fields
from pathlib import Path

import pytest
import typer
import yaml

from premover_data.cli.app import app, main
from premover_data.cli.derive import options
from premover_data.executors import Jobs, RayOptions
from premover_data.stages.cache_hidden import CacheConfig
from premover_data.stages.demos import DemosConfig
from premover_data.stages.evaluate import EvaluateConfig
from premover_data.stages.train_heads import TrainConfig
from premover_data.stages.prefixes import PrefixesConfig
from premover_data.stages.replay import ReplayConfig
from premover_data.stages.rollout import RolloutConfig

REPO = Path(__file__).parent.parent
COMMANDS = {"demos": (DemosConfig, Jobs), "replay": (ReplayConfig, Jobs), "prefixes": (PrefixesConfig, Jobs),
            "cache-hidden": (CacheConfig, Jobs), "train-heads": (TrainConfig,), "evaluate": (EvaluateConfig,),
            "rollout": (RolloutConfig, Jobs)}
CLICK = typer.main.get_command(app)


def parse(command: str, args: list[str]) -> dict:
    """The command's parameter values for `args`, as click parses them (callbacks run; the command does not)."""
    with CLICK.commands[command].make_context(command, list(args)) as ctx:
        return dict(ctx.params)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_config_field_is_one_option_with_its_default_and_help(command):
    params = {p.name: p for p in CLICK.commands[command].params}
    for cls in COMMANDS[command]:
        declared = [f for f in fields(cls) if f.metadata.get("cli", True)]
        derived = options(cls)
        nested = sum(len(fields(RayOptions)) - 1 for f in declared if f.name == "ray")
        assert len(derived) == len(declared) + nested
        for option in derived:
            assert option.name in params, (command, option.name)
            assert params[option.name].help, (command, option.name)  # a help text, written on the field
    # the defaults parse back to the config's own defaults
    values = parse(command, [])
    for cls in COMMANDS[command]:
        built = {o.path: o.parse(values[o.name]) for o in options(cls)}
        for f in fields(cls):
            if (f.name,) in built:
                default = f.default if f.default is not MISSING else f.default_factory()
                assert built[(f.name,)] == default, (command, f.name)


def test_the_option_names_the_commands_had_before_stay(tmp_path):
    """Flags named on a field (`--protocol`, `--asset-root`, `--hidden-width`) and the Ray options of Jobs."""
    rollout = {p.name: p.opts for p in CLICK.commands["rollout"].params}
    assert rollout["protocol"] == ["--protocol"] and rollout["ray_address"] == ["--ray-address"]
    assert {p.name: p.opts for p in CLICK.commands["replay"].params}["asset_root"] == ["--asset-root"]
    assert {p.name: p.opts for p in CLICK.commands["train-heads"].params}["hidden_width"] == ["--hidden-width"]


def test_a_params_section_gives_the_defaults_and_the_command_line_wins(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text(yaml.safe_dump({"rollout": {
        "tasks": "0-2", "episodes": [15, 16], "protocols": "full,premover", "alpha": 0.5, "steps_per_token": 3,
        "workers": 4, "ray_cpus": 2.0, "commit_on_full_prompt": True}, "heads": {"hidden": 64, "lr": 0.01}}))
    values = parse("rollout", ["--params", "params.yaml:rollout", "--steps-per-token", "7"])
    assert (values["tasks"], values["episodes"], values["protocol"]) == ("0-2", "15,16", "full,premover")
    assert (values["alpha"], values["steps_per_token"], values["workers"]) == ("0.5", 7, 4)
    assert values["ray_cpus"] == 2.0 and values["commit_on_full_prompt"] is True
    heads = parse("train-heads", ["--params", "params.yaml:heads"])
    assert heads["hidden_width"] == 64 and heads["lr"] == 0.01 and str(heads["hidden"]) == "data/hidden"


@pytest.mark.parametrize("section, message", [
    ("heads", "--params params.yaml:heads: 'epoch' is not a parameter of `train-heads` (its parameters: "),
    ("nowhere", "--params params.yaml: no section 'nowhere' (sections: heads)"),
    ("broken", "--params broken.yaml: not YAML (expected ',' or ']', but got '<stream end>' at line 2, column 1)"),
    ("typed", "--params typed.yaml:typed: lr: Invalid value for '--lr': Input should be a valid number"),
])
def test_a_wrong_params_section_is_one_line_before_anything_runs(tmp_path, monkeypatch, capsys, section, message):
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text(yaml.safe_dump({"heads": {"epoch": 3}}))
    Path("broken.yaml").write_text("heads: [1, 2\n")
    Path("typed.yaml").write_text(yaml.safe_dump({"typed": {"lr": "fast"}}))
    file = {"broken": "broken.yaml", "typed": "typed.yaml"}.get(section, "params.yaml")
    with pytest.raises(SystemExit) as exit_:
        main(["train-heads", "--params", f"{file}:{section}", "--out", str(tmp_path / "heads")])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.startswith(f"error: {message}") and err.count("\n") == 1, err
    assert not (tmp_path / "heads").exists()


def stage_commands():
    """(pipeline folder, command, its arguments) of every dvc.yaml stage that passes a params.yaml section."""
    for dvc_file in (REPO / "dvc.yaml", *sorted(REPO.glob("pipelines/*/dvc.yaml"))):
        for name, stage in yaml.safe_load(dvc_file.read_text())["stages"].items():
            for part in str(stage.get("cmd", "")).split("&&"):
                words = shlex.split(part)
                if "--params" in words:
                    yield pytest.param(dvc_file.parent, words[1], words[2:], id=f"{dvc_file.parent.name}:{name}")


@pytest.mark.parametrize("folder, command, args", list(stage_commands()))
def test_every_dvc_stage_section_is_parameters_of_its_command(folder, command, args, monkeypatch):
    """Each stage's params.yaml section parses as its command's options, every key to its value; the section is
    one DVC tracks for the stage (a change to it re-runs the stage)."""
    monkeypatch.chdir(folder)
    file, section = args[args.index("--params") + 1].split(":")
    values = parse(command, args)
    for key, value in yaml.safe_load(Path(file).read_text())[section].items():
        name = {o.key: o.name for cls in COMMANDS.get(command, ()) for o in options(cls)}.get(key, key)
        given = values[name]
        if isinstance(given, (list, tuple)):  # a repeatable option: one value or a list in the file
            assert [str(v) for v in given] == [str(v) for v in (value if isinstance(value, list) else [value])]
        else:
            assert str(getattr(given, "value", given)) == str(value), (key, given)
    stage = next(s for s in yaml.safe_load((folder / "dvc.yaml").read_text())["stages"].values()
                 if f"premover-data {command} " in str(s.get("cmd", "")) and f"{file}:{section}" in str(s["cmd"]))
    assert section in stage["params"]


@pytest.mark.parametrize("folder, command, args", list(stage_commands()))
def test_no_params_key_restates_the_default_of_its_option(folder, command, args, monkeypatch, tmp_path):
    """params.yaml holds only what departs from the code's defaults (a key equal to one restates the code, and goes
    stale when the default changes); the keys a dvc.yaml writes into a command line (${section.key}) are excepted,
    since the line needs them."""
    monkeypatch.chdir(folder)
    file, section = args[args.index("--params") + 1].split(":")
    interpolated = set(re.findall(r"\$\{(\w+)\.(\w+)", Path("dvc.yaml").read_text()))
    defaults = parse(command, [])
    same = {key: value for key, value in yaml.safe_load(Path(file).read_text())[section].items()
            if (section, key) not in interpolated
            and given_alone(command, section, key, value, defaults, tmp_path) is None}
    assert same == {}, f"{folder.name}/{file}: {section}: the defaults restated"


def given_alone(command: str, section: str, key: str, value, defaults: dict, tmp_path: Path):
    """The options a params.yaml section holding only `key` changes from the command's `defaults` (None: none)."""
    (tmp_path / "one.yaml").write_text(yaml.safe_dump({section: {key: value}}))
    one = parse(command, ["--params", f"{tmp_path / 'one.yaml'}:{section}"])
    return {k: v for k, v in one.items() if k != "params" and v != defaults[k]} or None
