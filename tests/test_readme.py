"""The README and the docs/ pages against the program: every command line they quote names a command that exists with
options that exist, every option they mention is one of the program's (or of the other tools they name), every link
resolves, the README's Python example runs; the README stays a ten-minute read, and none of them cites an issue
number or a commit id."""

import re
from pathlib import Path

import click
import typer.main

from premover_data.cli.app import app

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")
PAGES = {path.relative_to(REPO).as_posix(): path.read_text(encoding="utf-8")
         for path in (REPO / "README.md", *sorted((REPO / "docs").glob("*.md")))}
SCALE = PAGES["docs/scale.md"]
GLOBAL = {"--help", "--debug", "--version"}
# options of the other tools the README quotes (ray start, ray get-auth-token, lerobot-eval, pytest); the
# benchmarks' and scripts' are read
OTHER_TOOLS = {"--head", "--address", "--port", "--node-ip-address", "--generate", "--env", "--strict-markers",
               "--durations"}


def commands() -> dict[str, click.Command]:
    """Every command by its full name (`show frames` included)."""
    root = typer.main.get_command(app)
    found = {}

    def walk(group, prefix):
        for name, command in group.commands.items():
            if hasattr(command, "commands"):  # a group (Typer's own is no click.Group): `show frames`
                walk(command, f"{prefix}{name} ")
            else:
                found[f"{prefix}{name}"] = command

    walk(root, "")
    return found


def options(command: click.Command) -> set[str]:
    return {o for p in command.params for o in (*p.opts, *p.secondary_opts) if o.startswith("--")}


def script_options() -> dict[str, set[str]]:
    """The options each benchmark and script parses (argparse), by file name; conftest.py: the test command's."""
    files = (*REPO.glob("benchmarks/*.py"), *REPO.glob("scripts/**/*.py"), REPO / "tests" / "conftest.py")
    return {p.name: set(re.findall(r"""["'](--[a-z][a-z0-9-]*)["']""", p.read_text())) for p in files}


def blocks(section: str) -> list[str]:
    """A section's paragraphs, top-level list items (with their nested items) and table rows."""
    out, current = [], []
    for line in section.splitlines():
        if current and (not line.strip() or line.startswith(("- ", "| "))):
            out.append("\n".join(current))
            current = []
        current.append(line)
    return out + ["\n".join(current)]


def quoted_lines() -> list[str]:
    """Every `premover-data ...` the README and the docs quote, in inline code or in a code block."""
    text = "\n".join(PAGES.values())
    inline = re.findall(r"`(premover-data [^`]*)`", text)
    blocks = [line.strip() for block in re.findall(r"```[a-z]*\n(.*?)```", text, re.S)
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


def test_every_option_the_readme_mentions_is_an_option_of_what_it_is_said_of():
    """An option the prose mentions belongs to the command or script it is said of: a quoted command line's own
    (checked above), `NAME's --option` NAME's, else the section's command (`## Replay (premover-data replay)`),
    a command or script the same paragraph or list item names, or a tool the README quotes; only where nothing is
    named can it be any command's."""
    known, scripts = commands(), script_options()
    wrong = []
    for section in (part for page in PAGES.values()  # code blocks: the quoted-lines test
                    for part in re.split(r"\n(?=#{2,3} )", re.sub(r"```.*?```", "", page, flags=re.S))):
        title = section.splitlines()[0]
        home = re.search(r"`premover-data ([a-z-]+)`", title)
        home = home.group(1) if home and home.group(1) in known else None
        for block in blocks(section):
            pool = set(GLOBAL) | OTHER_TOOLS | set().union(*(o for name, o in scripts.items() if name in block))
            named = [c for c in known if re.search(rf"(?<![\w/-]){re.escape(c)}(?![\w/-])", block)]
            pool |= set().union(*(options(known[c]) for c in ([home] if home else named)))
            if not home and not named and not any(name in block for name in scripts):
                pool |= set().union(*map(options, known.values()))  # nothing to attribute it to
            for found in re.finditer(r"(?<![\w-])--[a-z][a-z0-9-]*", block):
                option, before = found.group(0), block[max(0, found.start() - 80):found.start()]
                quoted = re.search(r"`premover-data ([^`]*)$", before)
                if quoted and any(quoted.group(1).startswith(f"{name} ") for name in known):
                    continue  # inside a quoted command line (`show tables` one too)
                said_of = re.search(r"(?<![\w-])([a-z-]+)'s? `$", before)
                allowed = options(known[said_of.group(1)]) if said_of and said_of.group(1) in known else pool
                if option not in allowed:
                    wrong.append(f"{title.strip('# ')[:40]}: {option} in {block.strip()[:90]!r}")
    assert wrong == []


def test_the_readme_names_the_paper_by_title_and_arxiv_id_not_by_a_path_no_clone_has():
    assert "Premover: Fast Vision-Language-Action Control by Acting Before Instructions Are Complete" in (
        README.replace("\n", " ").replace("*", "")) and "arXiv:2605.12160" in README
    assert "../shared" not in README.split("## Two commands")[0] and "premover-paper.tex" not in README


def test_every_link_resolves_and_the_readme_links_every_page():
    """A relative link of the README or a page names a file of the checkout (an anchor after # aside); the README
    links every docs/ page, and every page links back."""
    broken = [f"{name}: {target}" for name, text in PAGES.items()
              for target in re.findall(r"\]\(([^)\s]+)\)", text)
              if not re.match(r"[a-z]+://", target) and not ((REPO / name).parent / target.split("#")[0]).exists()]
    assert broken == []
    linked = set(re.findall(r"\]\((docs/[\w.-]+\.md)\)", README))
    assert linked == set(PAGES) - {"README.md"}
    assert all("](../README.md)" in text for name, text in PAGES.items() if name != "README.md")


def test_the_readme_is_a_ten_minute_read():
    assert len(README.splitlines()) <= 300


def test_no_issue_number_or_commit_id_in_the_readme_the_docs_or_the_code():
    """A user cannot follow the team's issue numbers or commit ids; the README, the docs and the package say what
    they mean instead. Another project's are cited with the project (owner/name) just before them."""
    code = {p.relative_to(REPO).as_posix(): p.read_text(encoding="utf-8")
            for p in (REPO / "premover_data").rglob("*") if p.suffix in (".py", ".yaml", ".md")}
    citation = re.compile(r"(?i)\bissues? #?\d+\b|(?<![\w/-])#\d{1,4}\b|\b(?:commit|at) [0-9a-f]{7,40}\b")
    cited = [f"{name}: {m.group(0)}" for name, text in {**PAGES, **code}.items() for m in citation.finditer(text)
             if not re.search(r"\b[A-Za-z][\w-]+/[A-Za-z][\w.-]+\b", text[max(0, m.start() - 40):m.start()])]
    assert cited == []
    assert citation.search("see issue #34") and citation.search("made at 4ce6865")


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
    held = SCALE.split("<!-- scale:begin -->\n")[1].split("\n<!-- scale:end -->")[0]
    assert held == printed
    assert "| LIBERO, 4 suites | 40 | 720 |" in held  # 40 files, 18 demos each (10 train, 5 calibration, 3)


def test_the_scale_tables_numbers_follow_from_what_they_rest_on():
    """The tables' numbers recomputed here from the facts they rest on, not through scale.py: the manifests' files
    and split rules (50 demos a file, the evaluation split capped at 3 demos), the mean demo lengths of LeRobot's
    no-op-filtered LIBERO conversions (frames / episodes; VLA-Arena publishes none: 150 assumed), params.yaml's
    frame stride and rollout settings, four prefixes per frame, a bf16 pair of 512 image and 12 prefix tokens at
    width 2048, 127 kB of frames Parquet a frame (measured), 200 pairs/s on one GPU (the FLOP ceiling)."""
    import math

    import yaml

    means = {"libero_spatial": 53229 / 434, "libero_object": 67309 / 457, "libero_goal": 52895 / 433,
             "libero_10": 104280 / 388}
    held = SCALE.split("<!-- scale:begin -->\n")[1].split("\n<!-- scale:end -->")[0]
    for name, label in (("libero", "LIBERO, 4 suites"), ("vla_arena", "VLA-Arena, level 1")):
        manifest = yaml.safe_load((REPO / "manifests" / f"{name}.yaml").read_text())
        params = yaml.safe_load((REPO / "pipelines" / name / "params.yaml").read_text())
        split = manifest["split"]
        per_file = sum(min(last, 49) - first + 1 for first, last in (split["train"], split["calibration"])) + min(
            split["evaluation"][1] - split["evaluation"][0] + 1, 3)
        files = [f["path"] for f in manifest["files"]]
        stride = params["replay"].get("frame_stride", 4)  # params.yaml holds only what departs from the default
        frames = sum(per_file * math.ceil(means.get(f.split("/")[0], 150.0) / stride) for f in files)
        pairs = 4 * frames
        rollout = params["rollout"]
        first, last = map(int, rollout["episodes"].split("-"))
        tasks = sum(int(str(s["tasks"]).split("-")[1]) + 1 for s in rollout["suites"].values())
        episodes = tasks * (last - first + 1) * len(rollout["protocols"].split(","))
        if name == "libero":  # its calibration sweep: episodes 10-14 of every task, premover, 11 alphas
            episodes += tasks * 5 * len(params["calibrate"]["alpha"].split(","))
        row = (f"| {label} | {len(files)} | {len(files) * per_file:,} | {frames:,} | {pairs:,} | "
               f"{frames * 127_000 / 1e9:.1f} GB | {pairs * (512 + 12) * 2048 * 2 / 1e12:.2f} TB | {episodes:,} |")
        assert row in held.splitlines(), (row, held)
        # recipe v2: at most 16 frames a demo, 8 prefixes a frame; 18 layers; per layer two pooled bf16 vectors
        v2 = sum(per_file * min(16, math.ceil(means.get(f.split("/")[0], 150.0) / stride)) * 8 for f in files)
        layer = v2 * (512 + 12) * 2048 * 2
        stored = len(str(params["cache"]["layers"]).split(","))
        assert params["cache"]["recipe"] == "v2" and stored == 4  # the pipelines' choice: layers 6, 9, 12, 15
        assert (f"| {label} | {v2:,} | {layer / 1e12:.2f} TB | {18 * layer / 1e12:.2f} TB | "
                f"{stored * layer / 1e12:.2f} TB | {v2 * 18 * 2 * 2048 * 2 / 1e9:.1f} GB | "
                f"{v2 / (200 * 13 / 18) / 3600:.2g} |") in held.splitlines()
        # the costs at the pipelines' recipe: every layer's forward over v2's pairs; one pass of the heads over the
        # training split's pairs (LIBERO: demos 0-9 of 18 a file), four layers each at 950 pairs/s (the disk's bound)
        assert f"| {label} | cache-hidden (P) | {v2 / (200 * 13 / 18) / 3600:.2g} |" in held
        heads = params["heads"]["epochs"] * v2 * (split["train"][1] - split["train"][0] + 1) / per_file * stored / 950
        assert f"| {label} | train-heads (P, one GPU) | {heads / 3600:.2g} |" in held
        # the backbones beside each other: GR00T-N1.7's two 256 px cameras are 64 tokens each (16 px patches, 2x2
        # merge), 16 language layers kept, a chunk every 8 steps (LeRobot on LIBERO) where openpi's pi05 replans
        # every 5; the chunks of an episode at each rollout suite's step limit (LIBERO: 220, 280, 300, 520)
        limits = {"libero_spatial": 220, "libero_object": 280, "libero_goal": 300, "libero_10": 520}
        budgets = [s["max_steps"] or limits.get(suite, 600 if suite == "long_horizon" else 300)
                   for suite, s in rollout["suites"].items()]
        for backbone, image, depth, replan in (("pi05", 512, 18, 5), ("GR00T-N1.7", 128, 16, 8)):
            one = v2 * (image + 12) * 2048 * 2
            chunks = sum(math.ceil(b / replan) for b in budgets) / len(budgets)
            assert (f"| {label} | {backbone} | {image} + 12 | {one / 1e12:.2f} TB | {depth} | "
                    f"{depth * one / 1e12:.2f} TB | {replan} | {chunks:.1f} |") in held.splitlines(), backbone


def test_the_readme_shows_the_embedded_defaults_table_as_pinned_beside_the_papers():
    """The embedded default's Table 1 is quoted byte for byte as the main job writes it (its md5 is dvc.lock's for
    data/rollout/table.md, so a change of the default's rollout fails here until the README follows), and the
    revision's column is the paper's numbers that `show tables` prints beside ours."""
    import hashlib

    import yaml

    from premover_data.tables import PAPER_TABLE2

    section = README.split("The embedded default's Table 1", 1)[1]
    table = section.split("method:\n\n", 1)[1].split("\n\nThe paper's", 1)[0] + "\n"
    lock = yaml.safe_load((REPO / "dvc.lock").read_text())["stages"]["rollout"]["outs"]
    assert hashlib.md5(table.encode()).hexdigest() == next(o["md5"] for o in lock
                                                           if o["path"] == "data/rollout/table.md")
    rows = [[cell.strip() for cell in line.strip("|").split("|")]
            for line in section.split("| --- | --- | --- |\n", 1)[1].split("\n\n")[0].splitlines()]
    revision = {protocol: cell for protocol, _, cell in rows}
    paper = PAPER_TABLE2[("libero", "typing")]
    assert {k: v for k, v in revision.items() if v} == {k: f"{s}%, {w} s" for k, (s, w) in paper.items()}
