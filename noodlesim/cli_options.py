"""Command-line options made from the fields of config dataclasses.

A config field is the one source of an option's value type, its choices (a ``Literal`` annotation) and
its default; the command line adds the flag and the help. :func:`click_option` serves the
``noodlesim`` command (click), :func:`add_argument` ``python -m learn.train`` (argparse). Range
checks stay in the configs: a bad value reaches the config, whose ConfigError names the field, and the
command line maps that field to its flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from noodlesim.config import SceneConfig, literal_values

MISSING: Any = dataclasses.MISSING


@dataclass(frozen=True)
class FieldSpec:
    """What a command line needs to know of one config field."""

    name: str
    value_type: Any  # int, float, str or bool; any other annotation (tuple, a nested config) as it is
    choices: tuple[str, ...] | None  # the Literal's values
    default: Any  # MISSING where the field has none (a required option)
    optional: bool  # the annotation admits None


def field_spec(cls: type, name: str) -> FieldSpec:
    """The spec of field ``name`` of dataclass ``cls``: its resolved annotation and its default."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if name not in fields:
        raise KeyError(f"{cls.__name__} has no field {name!r}")
    f = fields[name]
    hint = typing.get_type_hints(cls)[name]
    optional = False
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        optional = len(args) < len(typing.get_args(hint))
        if len(args) == 1:
            hint = args[0]
    choices = literal_values(hint) if typing.get_origin(hint) is typing.Literal else None
    if f.default is not MISSING:
        default = f.default
    elif f.default_factory is not MISSING:
        default = typing.cast(Any, f.default_factory)()
    else:
        default = MISSING
    return FieldSpec(name, str if choices else hint, choices, default, optional)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def click_option(
    cls: type,
    name: str,
    *param_decls: str,
    help: str,
    default: Any = MISSING,
    type: Any = None,
    **kwargs: Any,
):
    """A ``click.option`` for field ``name`` of ``cls``: flag ``--name-with-dashes`` unless
    ``param_decls`` say otherwise, ``click.Choice`` of a Literal's values, the field's default (shown
    in ``--help``) unless ``default`` is given (None: the option is optional and has no default),
    the field's value type unless ``type`` is given."""
    import click

    spec = field_spec(cls, name)
    if default is MISSING:
        default = spec.default
    if type is None:
        if spec.choices:
            type = click.Choice(spec.choices)
        elif spec.value_type in (int, float, str):
            type = spec.value_type
    if spec.value_type is bool and type is None:
        kwargs.setdefault("is_flag", True)
    kwargs.setdefault("show_default", default is not None and default is not MISSING)
    if default is MISSING:
        kwargs.setdefault("required", True)
    else:
        kwargs["default"] = default
    return click.option(*(param_decls or (_flag(name),)), type=type, help=help, **kwargs)


def add_argument(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    name: str,
    *flags: str,
    help: str,
    default: Any = MISSING,
    dest: str | None = None,
) -> argparse.Action:
    """An argparse option for field ``name`` of ``cls`` (flag ``--name-with-dashes`` unless ``flags``
    say otherwise) that is absent from the parsed namespace unless given (``argparse.SUPPRESS``), so
    a caller knows which fields were set; the help shows ``default`` (the field's unless given; a
    text is shown as it is).
    A field without a default is a required option; a bool field a ``store_true`` flag."""
    spec = field_spec(cls, name)
    if default is MISSING:
        default = spec.default
    kwargs: dict[str, Any] = {"dest": dest or name, "default": argparse.SUPPRESS}
    if spec.value_type is bool:
        kwargs["action"] = "store_true"
    else:
        if spec.choices:
            kwargs["choices"] = spec.choices
        elif spec.value_type in (int, float, str):
            kwargs["type"] = spec.value_type
            kwargs["metavar"] = name.upper()
    if default is MISSING:
        kwargs["required"] = True
    elif spec.value_type is not bool and default is not None:
        help = f"{help} (default: {default})"
    return parser.add_argument(*(flags or (_flag(name),)), help=help, **kwargs)


def option_text(value: float, per_unit: float = 1.0, to_si: Callable[[float], float] = lambda x: x) -> str:
    """``value`` (SI) in option units (``value * per_unit``) as short a text as ``to_si`` reads back to
    exactly ``value``."""
    for fmt in ("g", ".12g", ".17g"):
        text = format(value * per_unit, fmt)
        if to_si(float(text)) == value:
            break
    return text


# The SceneConfig fields whose own fields scene options set.
OptionConfig = Literal["strip", "physics"]


@dataclass(frozen=True)
class SceneOption:
    """A command-line option of one field of a scene's strip or physics config (``config``: the
    SceneConfig field that holds it): its flag, and the conversions between the option's value (in the
    option's unit) and the field's (SI)."""

    config: OptionConfig
    field: str
    flag: str
    to_field: Callable[[Any], Any]  # the parsed option value -> the field's value
    to_text: Callable[[Any], str]  # the field's value -> option text that ``to_field`` reads back exactly

    @property
    def keyword(self) -> str:
        """The option's parameter name in a click command (``--curl-radius-mm``: ``curl_radius_mm``)."""
        return self.flag.removeprefix("--").replace("-", "_")

    @property
    def path(self) -> str:
        """The field as a ConfigError names it (``strip.curl_radius_m``)."""
        return f"{self.config}.{self.field}"

    @property
    def config_class(self) -> type:
        """The config dataclass that holds the field (SceneConfig's annotation of ``config``)."""
        return typing.get_type_hints(SceneConfig)[self.config]


def _mm_to_curl_radius_m(mm: float) -> float | None:
    return None if mm == 0 else mm / 1000.0


def _same(value: Any) -> Any:
    return value


# The strip and physics options that every scene-building command takes (noodlesim.cli.scene_options),
# the one table of their flags and units: the command line reads them with it, config errors name them
# with it, and the dataset card writes a scene's command line with it.
SCENE_FIELD_OPTIONS: tuple[SceneOption, ...] = (
    SceneOption("strip", "section", "--section", _same, str),
    SceneOption("strip", "segments", "--segments", _same, str),
    SceneOption(
        "strip",
        "curl_radius_m",
        "--curl-radius-mm",
        _mm_to_curl_radius_m,
        lambda m: "0" if m is None else option_text(m, 1e3, lambda mm: mm / 1000.0),
    ),
    SceneOption(
        "strip",
        "young_pa",
        "--young-mpa",
        lambda mpa: mpa * 1e6,
        lambda pa: option_text(pa, 1e-6, lambda mpa: mpa * 1e6),
    ),
    SceneOption("strip", "friction", "--friction", _same, option_text),
    SceneOption("strip", "mass_spread", "--mass-spread", _same, option_text),
    SceneOption("strip", "friction_spread", "--friction-spread", _same, option_text),
    SceneOption("strip", "young_spread", "--young-spread", _same, option_text),
    SceneOption("strip", "material_seed", "--material-seed", _same, str),
    SceneOption("physics", "cone", "--friction-cone", _same, str),
    SceneOption("physics", "impratio", "--impratio", _same, option_text),
)
OPTION_OF_PATH: dict[str, SceneOption] = {o.path: o for o in SCENE_FIELD_OPTIONS}


def scene_changes(options: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``{"strip": {field: value}, "physics": {field: value}}`` for the scene options given (``options``:
    keyword -> parsed value, None where not given). A keyword that is no scene option is a TypeError."""
    known = {o.keyword: o for o in SCENE_FIELD_OPTIONS}
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise TypeError(f"no scene option {unknown}; the scene options are {sorted(known)}")
    changes: dict[str, dict[str, Any]] = {config: {} for config in literal_values(OptionConfig)}
    for keyword, value in options.items():
        if value is not None:
            option = known[keyword]
            changes[option.config][option.field] = option.to_field(value)
    return changes


def comma_ints(text: str) -> list[int]:
    """An argparse ``type``: comma-separated integers ("0,1,5"), at least one."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"at least one integer, got {text!r}")
    return values


def int_in(lo: int, hi: int | None = None):
    """An argparse ``type``: an integer in [lo, hi] (hi None: at least lo)."""
    allowed = f"an integer in [{lo}, {hi}]" if hi is not None else f"an integer >= {lo}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{allowed}, got {text!r}") from None
        if not (lo <= value and (hi is None or value <= hi)):
            raise argparse.ArgumentTypeError(f"{allowed}, got {value}")
        return value

    return parse
