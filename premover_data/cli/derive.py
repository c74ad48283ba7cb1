"""Command options derived from config dataclasses: a command names the configs it takes and receives them built.

    @app.command()
    @derive(config=ReplayConfig, jobs=Jobs)
    def replay(out: Out = Path("data/frames"), *, config: ReplayConfig, jobs: Jobs) -> None: ...

`config` and `jobs` are replaced on the command line by one option per field (`--frame-stride`, `--workers`,
`--ray-address` for the nested `Jobs.ray.address`), with the field's default and help (parameters.param). Every
derived command also takes `--params FILE:SECTION`: that params.yaml section's values become the defaults of the
options it names (an option given on the command line still wins), so a DVC stage passes its whole section in one
flag and a key the command does not know fails in one line."""

from __future__ import annotations

import functools
import inspect
import types
import typing
from dataclasses import MISSING, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

import typer

from premover_data.errors import ConfigError
from premover_data.parameters import LIST_PARSERS, int_text


@dataclass(frozen=True)
class Derived:
    """One command-line option of a config field (nested fields flattened: `ray_address` for `ray.address`).
    `key` is its params.yaml key, the flattened field name; `name` the command's parameter, the flag's name."""

    key: str
    name: str
    path: tuple[str, ...]
    annotation: Any
    default: Any
    parse: Callable[[Any], Any]


def _same(value):
    return value


def _option(key: str, path: tuple[str, ...], kind, f) -> Derived:
    meta = f.metadata
    default = f.default if f.default is not MISSING else f.default_factory()
    decls = [meta["flag"]] if meta.get("flag") else []
    name = meta["flag"].lstrip("-").replace("-", "_") if meta.get("flag") else key
    info = typer.Option(*decls, help=meta.get("help") or None, min=meta.get("min"))
    if typing.get_origin(kind) is tuple:
        if meta.get("repeat"):
            return Derived(key, name, path, Annotated[Optional[list[Path]], info], None,
                           lambda values: tuple(str(v) for v in values or ()))
        (element, _) = typing.get_args(kind)
        text = int_text(default) if element is int else ",".join(map(str, default))
        return Derived(key, name, path, Annotated[str, info], text, LIST_PARSERS[element])
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        (inner,) = [a for a in typing.get_args(kind) if a is not type(None)]
        return Derived(key, name, path, Annotated[Optional[inner], info], default, _same)
    return Derived(key, name, path, Annotated[kind, info], default, _same)


def parsed(option: Derived, value):
    """An option's value parsed from its text (a list's '0,2,5-7'); a bad one is one line naming the option."""
    try:
        return option.parse(value)
    except ConfigError as exc:
        raise ConfigError(f"--{option.name.replace('_', '-')} {value!r}: {exc}") from None


def options(cls: type, prefix: str = "", path: tuple[str, ...] = ()) -> list[Derived]:
    """The command-line options of a config dataclass, in field order."""
    hints = typing.get_type_hints(cls)
    out: list[Derived] = []
    for f in fields(cls):
        if not f.metadata.get("cli", True):
            continue
        kind = hints[f.name]
        if is_dataclass(kind):
            out.extend(options(kind, f"{prefix}{f.name}_", (*path, f.name)))
        else:
            out.append(_option(prefix + f.name, (*path, f.name), kind, f))
    return out


def build(cls: type, values: dict[tuple[str, ...], Any], path: tuple[str, ...] = ()):
    """The config `cls` from parsed option values keyed by field path (fields without an option keep defaults)."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in fields(cls):
        here = (*path, f.name)
        if is_dataclass(hints[f.name]):
            kwargs[f.name] = build(hints[f.name], values, here)
        elif here in values:
            kwargs[f.name] = values[here]
    return cls(**kwargs)


def _load_params(ctx: typer.Context, value: Optional[str], keys: dict[str, str]) -> Optional[str]:
    """`--params FILE:SECTION`: the section's values become the command's defaults (click's default_map). `keys`
    maps a config field's key to its option's parameter where the two differ (`protocols` -> `protocol`)."""
    if not value:
        return value
    import yaml

    file, _, section = value.rpartition(":")
    if not file or not section:
        raise ConfigError(f"--params {value}: expected FILE:SECTION, e.g. params.yaml:replay")
    try:
        document = yaml.safe_load(Path(file).read_text()) or {}
    except OSError as exc:
        raise ConfigError(f"--params {file}: cannot read it ({exc.__class__.__name__}: {exc})") from None
    except yaml.YAMLError as exc:  # its text spans lines: the problem and where, in one
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ConfigError(f"--params {file}: not YAML ({getattr(exc, 'problem', None) or exc.__class__.__name__}"
                          f"{where})") from None
    if not isinstance(document.get(section), dict):
        raise ConfigError(f"--params {file}: no section {section!r} (sections: {', '.join(document) or 'none'})")
    known = {p.name: p for p in ctx.command.params if p.name != "params"}
    names = {**{n: n for n in known}, **keys}  # a field's key, or the option's own name (asset_root)
    defaults = {}
    for key, entry in document[section].items():
        if key not in names:
            offered = sorted(keys) + sorted(set(known) - set(keys.values()))
            raise ConfigError(f"--params {file}:{section}: {key!r} is not a parameter of `{ctx.command.name}` "
                              f"(its parameters: {', '.join(offered)})")
        multiple = getattr(known[names[key]], "multiple", False)
        if isinstance(entry, list) and not multiple:
            entry = ",".join(map(str, entry))
        elif multiple and not isinstance(entry, list):
            entry = [entry]
        option = known[names[key]]
        try:  # coerced here, where the file is known, as typer will (its message would name only the option)
            option.get_runtime_param().coerce(entry, param=option, ctx=ctx)
        except typer.BadParameter as exc:
            raise ConfigError(f"--params {file}:{section}: {key}: {exc.format_message()}") from None
        defaults[names[key]] = entry
    ctx.default_map = {**(ctx.default_map or {}), **defaults}
    return value


PARAMS_HELP = ("Defaults from a params.yaml section, e.g. params.yaml:replay: its keys are the stage config's field "
               "names (frame_stride for --frame-stride); options given on the command line override them.")


def derive(**configs: type) -> Callable:
    """Replace each keyword parameter named here (`config=ReplayConfig`) by the dataclass's options, and add
    `--params`; the command then receives the built dataclass under that keyword."""

    def wrap(command: Callable) -> Callable:
        hints = typing.get_type_hints(command, include_extras=True)
        derived = {name: options(cls) for name, cls in configs.items()}
        taken = [o.name for group in derived.values() for o in group]
        plain = [p for p in inspect.signature(command).parameters.values() if p.name not in configs]
        clash = sorted({n for n in taken if taken.count(n) > 1} | ({p.name for p in plain} & set(taken)))
        if clash:
            raise TypeError(f"{command.__name__}: options declared twice: {', '.join(clash)}")
        parameters = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY, annotation=hints[p.name]) for p in plain]
        parameters += [inspect.Parameter(o.name, inspect.Parameter.KEYWORD_ONLY, default=o.default,
                                         annotation=o.annotation) for group in derived.values() for o in group]
        keys = {o.key: o.name for group in derived.values() for o in group}

        def load(ctx: typer.Context, value: Optional[str]) -> Optional[str]:
            return _load_params(ctx, value, keys)

        option = typer.Option("--params", is_eager=True, callback=load, metavar="FILE:SECTION", help=PARAMS_HELP)
        parameters.append(inspect.Parameter("params", inspect.Parameter.KEYWORD_ONLY, default=None,
                                            annotation=Annotated[Optional[str], option]))

        @functools.wraps(command)
        def run(**kwargs):
            kwargs.pop("params", None)
            for name, cls in configs.items():
                values = {o.path: parsed(o, kwargs.pop(o.name)) for o in derived[name]}
                kwargs[name] = build(cls, values)
            return command(**kwargs)

        del run.__wrapped__  # typer reads the signature below, not the original's
        run.__signature__ = inspect.Signature(parameters)
        run.__annotations__ = {p.name: p.annotation for p in parameters}
        return run

    return wrap
