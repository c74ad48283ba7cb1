"""The three DVC graphs, declared from the pipeline registry (pipeline.py) and written from here: the embedded
default (dvc.yaml) and the real benchmarks' (pipelines/libero/dvc.yaml, pipelines/vla_arena/dvc.yaml).

A step names its command and what it passes; the rest comes from the registry: its inputs (the command's `reads`
under data/, its input options), its --out (the command's folder), its params.yaml section, its outputs (the
command's, under --out) and its code (the import closure of the commands it runs). `scripts/dvc_yaml.py` writes the
files; tests/test_architecture.py fails when a committed one differs from what this makes.

To add a stage: a `Command` in pipeline.py, then a `Step` in the graphs that run it, then scripts/dvc_yaml.py."""

from __future__ import annotations

import re
import textwrap
from dataclasses import dataclass, field, replace
from pathlib import Path

from premover_data.pipeline import FOLDERS, ROLLOUT_OUTPUTS, Output, code_dependencies, command, folder_path

WIDTH = 118  # the files' line length


@dataclass(frozen=True)
class Step:
    """A DVC stage running `command` (its subcommand `sub`: show's). `args`: its positional inputs (None: the command's `reads` under data/);
    `inputs`: input options, flag -> path; `flags`: further options (not inputs; DVC's ${...} among them); `out`:
    its --out (the command's folder by default); `section`: pass its params.yaml section with --params; `params`:
    what DVC tracks of params.yaml (the section by default); `deps`: inputs off its command line; `outputs`: in place
    of the command's, `extra`: besides them; `cache`: False keeps its outs out of DVC's cache (large data a
    pipeline keeps as files); `loop`: DVC's foreach or matrix, as lines; `then`: a command run after it; `note`:
    the stage's comment."""

    command: str
    name: str = ""
    sub: str = ""
    args: tuple[str, ...] | None = None
    inputs: dict[str, str] = field(default_factory=dict)
    flags: str = ""
    out: str = ""
    section: bool = True
    params: tuple[str, ...] | None = None
    deps: tuple[str, ...] = ()
    outputs: tuple[Output, ...] | None = None
    extra: tuple[Output, ...] = ()
    cache: bool = True
    loop: tuple[str, ...] = ()
    then: str = ""
    note: str = ""

    @property
    def entry(self):
        return command(self.command)

    @property
    def stage_name(self) -> str:
        return self.name or self.command

    @property
    def folder(self) -> str:
        return self.out or FOLDERS[self.entry.writes].as_posix()

    @property
    def arguments(self) -> tuple[str, ...]:
        """Its positional inputs: `args`, or the command's `reads` under data/."""
        return self.args if self.args is not None else tuple(under_data(r) for r in self.entry.reads)

    def cmd(self) -> str:
        entry = self.entry
        parts = ["premover-data", self.command, *([self.sub] if self.sub else []), *self.arguments,
                 *([f"--params params.yaml:{entry.section}"] if self.section and entry.section else []),
                 *(f"{flag} {path}" for flag, path in self.inputs.items()),
                 *([self.flags] if self.flags else []), f"--out {self.folder}"]
        return " ".join(parts) + (f" && {self.then}" if self.then else "")

    def stage(self, prefix: str) -> dict:
        """The stage's entries, in dvc.yaml's order: cmd, deps (inputs, then code), params, outs, metrics, plots."""
        after = re.findall(r"premover-data ([\w-]+)", self.then)  # a command run after it
        params = self.params if self.params is not None else (
            (self.entry.section,) if self.section and self.entry.section else ())
        outputs = [*(self.outputs if self.outputs is not None else self.entry.outputs), *self.extra]
        if not self.cache:
            outputs = [replace(o, cache=False) if o.section == "outs" else o for o in outputs]
        inputs = [*self.arguments, *self.deps, *self.inputs.values()]
        inputs = [d for d in inputs if not any(d.startswith(f"{e}/") for e in inputs)]  # a folder's file: the folder
        code = sorted({*self.entry.code(self.sub), *code_dependencies(after)})
        body = {"cmd": self.cmd(), "deps": [*inputs, *(prefix + path for path in code)]}
        if params:
            body["params"] = list(params)
        for section in ("outs", "metrics", "plots"):
            chosen = [o for o in outputs if o.section == section]
            if chosen:
                body[section] = [replace(o, path=f"{self.folder}/{o.path}" if o.path else self.folder)
                                 for o in chosen]
        return body


def under_data(name: str) -> str:
    """A registry input (a FOLDERS name, or a path under one) as a step's path."""
    return folder_path(name).as_posix()


@dataclass(frozen=True)
class Graph:
    """A dvc.yaml: `path` relative to the repository, its header comment, its steps, and what follows them (DVC's
    top-level plots, as text)."""

    path: str
    header: str
    steps: tuple[Step, ...]
    tail: str = ""

    @property
    def prefix(self) -> str:
        """How the file names the repository root (the pipelines run two folders down)."""
        return "../" * (len(Path(self.path).parts) - 1)

    def text(self) -> str:
        lines = [f"# {line}".rstrip() for line in self.header.strip().split("\n")] + ["stages:"]
        for step in self.steps:
            lines += stage_lines(step, step.stage(self.prefix))
        return "\n".join(lines) + "\n" + self.tail


def comment(head: str, note: str, indent: str) -> list[str]:
    """`head` with `note` as its comment, wrapped onto comment lines at `indent`."""
    if not note:
        return [head]
    first, *rest = textwrap.wrap(note, WIDTH - len(head) - 4) or [""]
    lines = [f"{head}  # {first}"]
    for line in textwrap.wrap(" ".join(rest), WIDTH - len(indent) - 2):
        lines.append(f"{indent}# {line}")
    return lines


def folded(cmd: str, indent: str) -> list[str]:
    """A command line as a folded block's lines: an option beside its value, `&&` opening a line."""
    units = []
    for word in cmd.split(" "):
        if units and (units[-1] == "&&" or units[-1].startswith("--") and not word.startswith("--")
                      and " " not in units[-1]):
            units[-1] += f" {word}"
        else:
            units.append(word)
    lines = [indent]
    for unit in units:
        if len(lines[-1]) + 1 + len(unit) > WIDTH and lines[-1].strip():
            lines.append(indent)
        lines[-1] += ("" if not lines[-1].strip() else " ") + unit
    return lines


def stage_lines(step: Step, body: dict) -> list[str]:
    lines = comment(f"  {step.stage_name}:", step.note, "    ")
    indent = "    "
    if step.loop:
        lines += [f"    {line}" for line in step.loop]
        if step.loop[0].startswith("foreach"):
            lines.append("    do:")
            indent = "      "
    cmd = body["cmd"]
    if len(indent) + len("cmd: ") + len(cmd) <= WIDTH:
        lines.append(f"{indent}cmd: {cmd}")
    else:
        lines.append(f"{indent}cmd: >-")
        lines += folded(cmd, indent + "  ")
    lines.append(f"{indent}deps:")
    lines += [f"{indent}  - {d}" for d in body["deps"]]
    if "params" in body:
        lines.append(f"{indent}params:")
        lines += [f"{indent}  - {p}" for p in body["params"]]
    for section in ("outs", "metrics", "plots"):
        for i, out in enumerate(body.get(section, [])):
            if i == 0:
                lines.append(f"{indent}{section}:")
            flags = [*(["persist: true"] if out.persist else []), *(["cache: false"] if not out.cache else []),
                     *([f"x: {out.plot[0]}", f"y: {out.plot[1]}"] if out.plot else [])]
            lines += comment(f"{indent}  - {out.path}{':' if flags else ''}", out.note, indent + "    ")
            lines += [f"{indent}      {flag}" for flag in flags]
    return lines


ROLLOUT = ("--steps-per-token ${rollout.steps_per_token} --delivery ${rollout.delivery}")
PER_SUITE = ("foreach: ${rollout.suites}  # suite -> its tasks and acting budget",)
CALIBRATION = (Output("calibration.json"), Output("calibration.png"),
               Output("plots/calibration.json", "plots", cache=False, plot=("alpha", "success"),
                      note="the calibration curve: success against alpha"))
HEADS_CONFIG = ("data/heads/config.json",)
CUTOFF = (Output("plots/cutoff.png", note="recipe v2's heads only (the revision's Figure 5): drop both for v1's"),
          Output("cutoff.json", "plots", cache=False, plot=("position", "readiness")))
TABLES = (Output("tables.md"), Output("tables.png"), Output("tables.json", cache=False))  # show tables' outputs
SEEDED = Output("metrics.json", "metrics", cache=False,
                note="mean +/- the seeds' standard deviation of success and wall-clock, and each seed's table")


def table1_flags(protocols: str, videos: str) -> str:
    """A LIBERO suite's Table 1 rollout (rollout@, and ablations@ on the same episodes): its tasks, budget and
    delivery, the evaluation episodes, the suite's calibrated alpha."""
    return ("--checkpoint ${cache.checkpoint} --suite ${key} --tasks ${item.tasks} --max-steps ${item.max_steps} "
            f"{ROLLOUT} --episodes ${{rollout.episodes}} --protocol {protocols} "
            f"--calibration data/calibrate/${{key}}/calibration.json --videos {videos} "
            "--workers ${rollout.workers} --executor ${rollout.executor}")


def table2_flags(suite: str, delivery: str, protocols: str, weighting: str = "") -> str:
    """A LIBERO suite's rollout on table2's tasks, budget, clock, seeds and episodes (table2@, and fixed@ on the
    same episodes); `weighting`: the injection's flags, for the methods that inject."""
    return (f"--checkpoint ${{cache.checkpoint}} --suite {suite} --tasks ${{table2.tasks}} "
            f"--max-steps ${{table2.max_steps}} --delivery {delivery} --clock ${{table2.clock}} "
            f"--seeds ${{table2.seeds}} --episodes ${{table2.episodes}} --protocol {protocols} "
            f"{weighting}--videos 0 --workers ${{rollout.workers}} --executor ${{rollout.executor}}")


def table_outputs(metrics: Output) -> tuple[Output, ...]:
    """A rollout's outputs with another metrics note."""
    return (*ROLLOUT_OUTPUTS[:-1], metrics)


def benchmark_chain(name: str) -> tuple[Step, ...]:
    """The chain from the files a user holds to the heads' evaluation: the same in both benchmarks' pipelines."""
    return (
        Step("verify", args=(f"../../manifests/{name}.yaml",), flags="--root ${data.root}", out="data/manifest.yaml",
             section=False, params=("data",), deps=("${data.root}",),
             note="the files present under data.root, pinned (size, sha256): data/manifest.yaml; the tracked list "
                  "stays"),
        Step("replay", inputs={"--manifest": "data/manifest.yaml"}, cache=False),
        Step("prefixes"),
        Step("cache-hidden", cache=False),
        Step("train-heads", inputs={"--prefixes": "data/prefixes"}),
        Step("evaluate", extra=CUTOFF),
    )


def benchmark_header(name: str, extra: str = "") -> str:
    return (f"{name}: the same chain as the embedded default, over the demo files of manifests/{name}.yaml that you "
            f"hold\n(any subset: `verify` writes the manifest of those present, and replay reads that one).\n{extra}"
            f"A DVC project of its own, so the repository root's DVC shows the embedded default only:\n"
            f"  cd pipelines/{name} && dvc repro          (paths here and in params.yaml are relative to this "
            f"folder)")


EMBEDDED = Graph("dvc.yaml", """\
The embedded default: synthesized demos in real LIBERO scenes -> replay -> prefixes -> cache-hidden on a tiny
random-init pi05 -> train-heads -> evaluate (on the evaluation split). Outputs are whole folders (DVC slows down
with many tracked files); the stages are resumable (their completion markers decide what is redone), so outputs
persist between runs. The heads train with lr 1e-3 here (the paper's 1e-4 needs far more steps than 2 cores give).
Written by scripts/dvc_yaml.py from premover_data/graphs.py: edit there.""", (
    Step("demos"),
    Step("replay", inputs={"--manifest": "data/demos/manifest.yaml"}, deps=("data/demos",),
         then="premover-data show frames data/frames --out data/frames/meta/frames.png"),
    Step("prefixes"),
    Step("backbone", inputs={"--demos": "data/demos"}),
    Step("cache-hidden", inputs={"--checkpoint": "data/backbone"}),
    Step("train-heads"),
    Step("evaluate"),
    Step("rollout", inputs={"--checkpoint": "data/backbone"}, deps=HEADS_CONFIG,
         note="a scripted policy (rollout/scripted.py) at the paper's 12 steps per token: 160 acting steps, "
              "episodes 15-16"),
))

LIBERO = Graph("pipelines/libero/dvc.yaml", benchmark_header("libero"), (
    *benchmark_chain("libero"),
    Step("rollout", name="calibrate", loop=PER_SUITE, section=False, params=("calibrate", "rollout"),
         args=("data/heads/heads.safetensors",), deps=HEADS_CONFIG, out="data/calibrate/${key}",
         flags="--checkpoint ${cache.checkpoint} --suite ${key} --tasks ${item.tasks} --max-steps ${item.max_steps} "
               f"{ROLLOUT} --episodes ${{calibrate.episodes}} --protocol premover --alpha ${{calibrate.alpha}} "
               "--workers ${rollout.workers} --executor ${rollout.executor}",
         extra=CALIBRATION,
         note="App. A: alpha swept on the calibration episodes 10-14, the highest mean success chosen"),
    Step("rollout", loop=PER_SUITE, section=False, out="data/rollout/${key}",
         deps=("data/calibrate/${key}/calibration.json", *HEADS_CONFIG),
         flags=table1_flags("${rollout.protocols}", "${rollout.videos}"),
         params=("rollout",),
         note="the paper's Table 1: 35 evaluation episodes per task, the same initial states for each protocol, "
              "premover at its suite's calibrated alpha; a few episodes filmed"),
    Step("rollout", name="ablations", loop=PER_SUITE, section=False, out="data/ablations/${key}",
         deps=("data/calibrate/${key}/calibration.json", *HEADS_CONFIG),
         flags=table1_flags("${ablations.protocols}", "0"),
         params=("ablations", "rollout"),
         note="the first paper's Table 3 (component ablation): the gate alone and the injection alone, on Table "
              "1's episodes and alpha; `table3` joins them to Table 1's folders"),
    Step("rollout", name="table2", section=False, out="data/table2/${item.suite}/${item.condition.name}",
         loop=("matrix:", "  suite: ${table2.suites}",
               "  condition: ${table2.conditions}  # {name, delivery}: data/table2/<suite>/<name>"),
         deps=("data/speech/schedule.json", "data/speech/hypotheses.json", *HEADS_CONFIG),
         flags=table2_flags("${item.suite}", "${item.condition.delivery}", "${table2.protocols}",
                            "--weighting ${table2.weighting} --alpha ${table2.alpha} "),
         params=("table2", "rollout.workers", "rollout.executor"), outputs=table_outputs(SEEDED),
         note="the revision's Table 2 (arXiv 2605.12160, Section 4): typing and speaking, its four methods (its "
              "Premover: the consensus protocol, region weighting at its alpha), three evaluation seeds, the "
              "episodes matched by (seed, task, initial state); the speaking conditions read the speech stage's "
              "files"),
    Step("rollout", name="sweep", section=False, out="data/sweep/runs/${item}",
         loop=("foreach: ${sweep.rates}",), deps=HEADS_CONFIG,
         flags="--checkpoint ${cache.checkpoint} --suite ${sweep.suite} --tasks ${sweep.tasks} "
               "--max-steps ${sweep.max_steps} --delivery ${sweep.delivery}:${item} --seeds ${sweep.seeds} "
               "--episodes ${rollout.episodes} --protocol ${sweep.protocols} "
               "--weighting ${table2.weighting} --alpha ${table2.alpha} --videos 0 "
               "--workers ${rollout.workers} --executor ${rollout.executor}",
         params=("sweep", "table2.weighting", "table2.alpha", "rollout.episodes", "rollout.workers",
                 "rollout.executor"),
         outputs=table_outputs(SEEDED),
         note="the revision's rate sweep (Figure 6): Full-prompt and Premover under uniform text at 25..200 words a "
              "minute on one suite, three seeds; `sweep-plot` joins them"),
    Step("rollout", name="fixed", section=False, out="data/fixed/${item}", loop=("foreach: ${table2.suites}",),
         deps=("data/speech/schedule.json", *HEADS_CONFIG),
         flags=table2_flags("${item}", "${fixed.delivery}", "${fixed.protocols}"),
         params=("fixed", "table2", "rollout.workers", "rollout.executor"), outputs=table_outputs(SEEDED),
         note="the revision's fixed-fraction baselines (its Table 5's layout, here under pi05): act once 0, 25, 50, "
              "75 or 100% of the instruction is heard, on table2's speaking episodes and seeds; `table5` joins "
              "them to table2's speaking folders"),
    Step("show", name="tables", sub="tables", args=("data/table2",), out="data/tables", section=False,
         outputs=TABLES,
         note="the revision's Table 2 (LIBERO the mean over its suites, per condition), the Wall per suite and "
              "Figure 1's waiting share, from table2's folders, beside the paper's numbers"),
    Step("show", name="table3", sub="tables", args=("data/rollout", "data/ablations"), out="data/table3",
         section=False, flags='--title "Table 3"', outputs=TABLES,
         note="the first paper's Table 3: Table 1's protocols and the ablations, mean success over the suites"),
    Step("show", name="table5", sub="tables", args=("data/table2", "data/fixed"), out="data/table5", section=False,
         flags='--title "Table 5" --condition speaking', outputs=TABLES,
         note="the revision's Table 5 layout: the fixed fractions beside table2's methods, speaking"),
    Step("show", name="sweep-plot", sub="rates", args=("data/sweep/runs",), out="data/sweep", section=False,
         outputs=(Output("rates.png"), Output("rates.json", cache=False)),
         note="Figure 6: success and wall-clock against words a minute, a line per method"),
    Step("speech",
         note="LIBERO's 130 instructions spoken at 150 WPM and recognised as a stream (faster-whisper, as the "
              "revision's: params.yaml); schedule.json is their recognised word times, for `--delivery "
              "schedule:data/speech/schedule.json`, hypotheses.json every hypothesis as it was made, for `--delivery "
              "hypotheses:data/speech/hypotheses.json` (table2's conditions)"),
), tail="""\
plots:
  - data/sweep/rates.json:
      x: wpm
      y: [full_success, consensus_success]
      title: "Rate sweep: success against words a minute"
  - rate sweep wall-clock:
      x: wpm
      y:
        data/sweep/rates.json: [full_wall_s, consensus_wall_s]
      title: "Rate sweep: mean wall-clock (s) against words a minute"
""")

VLA_ARENA = Graph("pipelines/vla_arena/dvc.yaml", benchmark_header("vla_arena"), (
    *benchmark_chain("vla_arena"),
    Step("rollout", loop=PER_SUITE, section=False, out="data/rollout/${key}", deps=HEADS_CONFIG,
         flags="--checkpoint ${cache.checkpoint} --suite ${key}/level_${item.level} --tasks ${item.tasks} "
               f"--max-steps ${{item.max_steps}} {ROLLOUT} --episodes ${{rollout.episodes}} "
               "--protocol ${rollout.protocols} --alpha ${rollout.alpha} --videos ${rollout.videos} "
               "--workers ${rollout.workers} --executor ${rollout.executor}",
         params=("rollout",),
         note="the paper's VLA-Arena table: level 1, 5 tasks per suite, evaluation episodes 15-49, three protocols, "
              "in VLA-Arena's own simulator (.venv-arena: link the asset tree into it with "
              "VLA_ARENA_ASSETS=pipelines/vla_arena/data/assets bash scripts/setup-vla-arena.sh, from the "
              "repository root)"),
    Step("rollout", name="table2", loop=("foreach: ${rollout.suites}",), section=False, out="data/table2/${key}",
         deps=("data/speech/schedule.json", *HEADS_CONFIG),
         flags="--checkpoint ${cache.checkpoint} --suite ${key}/level_${item.level} --tasks ${item.tasks} "
               "--max-steps ${item.max_steps} --delivery ${table2.delivery} --clock ${table2.clock} "
               "--seeds ${table2.seeds} --episodes ${rollout.episodes} --protocol ${table2.protocols} "
               "--weighting ${table2.weighting} --alpha ${table2.alpha} --videos 0 --workers ${rollout.workers} "
               "--executor ${rollout.executor}",
         params=("table2", "rollout.episodes", "rollout.workers", "rollout.executor"),
         outputs=table_outputs(SEEDED),
         note="the revision's VLA-Arena row of Table 2 (arXiv 2605.12160, Section 4): speaking, its four methods "
              "(its Premover: the consensus protocol, region weighting at its alpha), three evaluation seeds, the "
              "episodes matched by (seed, task, episode); the speaking condition reads the speech stage's schedule"),
    Step("show", name="tables", sub="tables", args=("data/table2",), out="data/tables", section=False,
         outputs=TABLES,
         note="the revision's VLA-Arena row of Table 2, from table2's folders, beside the paper's numbers"),
    Step("speech",
         note="the rollout suites' level-1 instructions spoken at 150 WPM and recognised as a stream "
              "(faster-whisper, as the revision's: params.yaml); "
              "schedule.json is their recognised word times, for `--delivery schedule:data/speech/schedule.json` "
              "(table2's), hypotheses.json every hypothesis as it was made, for "
              "`--delivery hypotheses:data/speech/hypotheses.json`"),
))

GRAPHS = (EMBEDDED, LIBERO, VLA_ARENA)
