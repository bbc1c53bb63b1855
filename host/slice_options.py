"""The slicing options shared by `adahost slice`, `print` and `layers`, and how they become
a printer profile and slice settings.

Values are checked by the pydantic models (through host.config), not by click, so a bad value
gets the same one-line error as a bad preset file. Import-light: typer and the standard library
here; host.config (pydantic) is imported inside `resolve_settings`.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Optional

import typer

if TYPE_CHECKING:
    from host.config import PrinterProfile
    from slicer.settings import SliceSettings

ProfileOpt = Annotated[str, typer.Option(
    "--profile", "-p", metavar="NAME|PATH",
    help="Printer profile: a name in config/printers or a .toml path.")]
PrintProfileOpt = Annotated[Optional[str], typer.Option(
    "--profile", "-p", metavar="NAME|PATH", show_default=False,
    help="Printer profile: a name in config/printers or a .toml path (default: the printer a "
    "sim://PRINTER port simulates, else generic_marlin).")]
PresetOpt = Annotated[str, typer.Option(
    "--preset", metavar="NAME|PATH",
    help="Slicing preset: a name in config/presets (paper, uniform) or a .toml path.")]
LayerHeightOpt = Annotated[Optional[float], typer.Option(
    "--layer-height", metavar="MM",
    help="Uniform layer thickness in mm; implies --uniform unless --adaptive is given.")]
AxisOpt = Annotated[Optional[str], typer.Option(
    "--axis", metavar="x|y|z", help="The part's axis that becomes the build axis: x, y or z.")]
RotateOpt = Annotated[Optional[float], typer.Option(
    "--rotate", metavar="DEG",
    help="Rotation about the build axis in degrees (counter-clockwise from above).")]
AdaptiveOpt = Annotated[Optional[bool], typer.Option(
    "--adaptive/--uniform", help="Adaptive or uniform layers (default: the preset's).",
    show_default=False)]
StrategyOpt = Annotated[Optional[str], typer.Option(
    "--strategy", metavar="paper|cusp|combined",
    help="Adaptive strategy: paper, cusp or combined; implies --adaptive.")]
RegionOpt = Annotated[Optional[list[str]], typer.Option(
    "--region", metavar="SPEC", show_default=False,
    help="A tolerance region, e.g. z=20:35,delta=0.02[,max_cusp=..,th_min=..,th_max=..,"
    "box=x0:y0:x1:y1]; repeatable.")]
SetOpt = Annotated[Optional[list[str]], typer.Option(
    "--set", metavar="KEY=VALUE", show_default=False,
    help="Any slice setting as key=value (e.g. infill_density=0.2); repeatable.")]

JobsOpt = Annotated[Optional[int], typer.Option(
    "--jobs", "-j", min=1, metavar="N", show_default=False,
    help="Slicing threads (default: the cores; the G-code is the same for any count).")]

DEFAULT_PROFILE = "generic_marlin"
DEFAULT_PRESET = "paper"
ADAPTIVE_STRATEGIES = ("paper", "cusp", "combined")


def resolve_settings(profile: str = DEFAULT_PROFILE, preset: str = DEFAULT_PRESET,
                     layer_height: float | None = None, axis: str | None = None,
                     rotate: float | None = None, adaptive: bool | None = None,
                     strategy: str | None = None, regions: list[str] | None = None,
                     sets: list[str] | None = None) -> tuple["PrinterProfile", "SliceSettings"]:
    """The printer profile and the preset with the command line applied on top.

    Precedence: preset < `--set` < the named options. ConfigError (one line) on a bad value.
    """
    from host.config import ConfigError, apply_overrides, load_preset, load_printer, parse_region

    printer = load_printer(profile)
    settings = load_preset(preset)
    if strategy is not None and strategy not in ADAPTIVE_STRATEGIES:
        raise ConfigError(f"--strategy '{strategy}': expected one of "
                          f"{', '.join(ADAPTIVE_STRATEGIES)}")
    if axis is not None:
        axis = axis.lower()
    set_keys = {item.partition("=")[0].strip() for item in sets or ()}
    if adaptive is None and "adaptive" not in set_keys:  # implied only when not said
        if strategy is not None:
            adaptive = True
        elif layer_height is not None:
            adaptive = False
    region_values = tuple(parse_region(r) for r in regions) if regions else None
    settings = apply_overrides(settings, list(sets or ()), layer_height=layer_height, axis=axis,
                               rotate_deg=rotate, adaptive=adaptive, strategy=strategy,
                               regions=region_values)
    if not math.isfinite(settings.rotate_deg):
        raise ConfigError(f"--rotate {settings.rotate_deg}: expected an angle in degrees")
    _check_thin_layers(settings)
    return printer, settings


# thinner than any FFF printer lays down; a typo (0.001 for 0.1) would otherwise mean an hour
# of slicing tens of thousands of layers
MIN_LAYER_MM = 0.01


def _check_thin_layers(settings: "SliceSettings") -> None:
    from host.config import ConfigError

    thicknesses = [("layer_height", settings.layer_height), ("th_min", settings.th_min),
                   ("first_layer_height", settings.first_layer_height)]
    thicknesses += [(f"region z={r.z_min:g}:{r.z_max:g} th_min", r.th_min)
                    for r in settings.regions]
    for name, value in thicknesses:
        if value is not None and value < MIN_LAYER_MM:
            raise ConfigError(f"{name} {value:g} mm: below {MIN_LAYER_MM:g} mm, thinner than "
                              "any FFF printer lays down")
