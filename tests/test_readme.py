"""The README against the program: every command line it quotes names a command that exists with options that
exist, every option it mentions is one of the program's (or of the other tools it names), and its Python example
runs."""

import re
from pathlib import Path

import click
import typer.main

from premover_data.cli.app import app

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
REPO = Path(__file__).resolve().parents[1]
GLOBAL = {"--help", "--debug", "--version"}
# options of the other tools the README quotes (ray start, ray get-auth-token, lerobot-eval, pytest); the
# benchmarks' and scripts' are read
OTHER_TOOLS = {"--head", "--address", "--port", "--node-ip-address", "--generate", "--env", "--strict-markers"}


def commands() -> dict[str, click.Command]:
    """Every command by its full name (`show frames` included)."""
    root = typer.main.get_command(app)
    found = {}

    def walk(group, prefix):
        for name, command in group.commands.items():
            if isinstance(command, click.Group):
                walk(command, f"{prefix}{name} ")
            else:
                found[f"{prefix}{name}"] = command

    walk(root, "")
    return found


def options(command: click.Command) -> set[str]:
    return {o for p in command.params for o in (*p.opts, *p.secondary_opts) if o.startswith("--")}


def script_options() -> set[str]:
    """The options the benchmarks and scripts parse (argparse)."""
    text = "".join(p.read_text() for p in (*REPO.glob("benchmarks/*.py"), *REPO.glob("scripts/**/*.py"),
                                           REPO / "tests" / "conftest.py"))  # and the test command's own
    return set(re.findall(r"""["'](--[a-z][a-z0-9-]*)["']""", text))


def quoted_lines() -> list[str]:
    """Every `premover-data ...` the README quotes, in inline code or in a code block."""
    inline = re.findall(r"`(premover-data [^`]*)`", README)
    blocks = [line.strip() for block in re.findall(r"```[a-z]*\n(.*?)```", README, re.S)
              for line in block.splitlines() if line.strip().startswith("premover-data ")]
    return inline + blocks


def test_every_quoted_command_line_names_a_command_and_its_options():
    known = commands()
    lines = quoted_lines()
    assert len(lines) > 20
    for line in lines:
        words = line.split()[1:]
        name = next((n for n in sorted(known, key=len, reverse=True) if " ".join(words).startswith(n)), None)
        if name is None:
            assert words[0] in GLOBAL or words[0] == "COMMAND", line
            continue
        for token in re.findall(r"--[a-z][a-z0-9-]*", line):
            assert token in options(known[name]) | GLOBAL, f"README: `{line}`: {name} has no option {token}"


def test_every_option_the_readme_mentions_exists():
    program = set().union(*map(options, commands().values())) | GLOBAL
    mentioned = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", README))
    assert mentioned - program - script_options() - OTHER_TOOLS == set()


def test_the_readme_names_the_paper_by_title_and_arxiv_id_not_by_a_path_no_clone_has():
    assert "Premover: Fast Vision-Language-Action Control by Acting Before Instructions Are Complete" in (
        README.replace("\n", " ").replace("*", "")) and "arXiv:2605.12160" in README
    assert "../shared" not in README.split("## Two commands")[0] and "premover-paper.tex" not in README


def test_the_python_example_runs(replayed, cached, tmp_path, monkeypatch, capsys):
    block = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "frames").symlink_to(replayed[1])
    (tmp_path / "data" / "hidden").symlink_to(cached[1])
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md", "exec"), {})
    key, split, mask, *shape, width = capsys.readouterr().out.split()
    assert key.endswith("/00000") and split == "train" and int(mask) >= 0
    assert " ".join(shape) == f"(512, {width})" and int(width) > 0


def test_the_scale_tables_are_what_scale_py_prints():
    import subprocess
    import sys

    printed = subprocess.run([sys.executable, str(REPO / "benchmarks" / "scale.py")], capture_output=True, text=True,
                             check=True).stdout.strip()
    held = README.split("<!-- scale:begin -->\n")[1].split("\n<!-- scale:end -->")[0]
    assert held == printed
    assert "| LIBERO, 4 suites | 40 | 720 |" in held  # 40 files, 18 demos each (10 train, 5 calibration, 3)
