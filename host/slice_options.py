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
    "--axis", metavar="x|y|z|-x|-y|-z", help="The part's axis that becomes the build axis "
    "(pointing up): x, y or z; -x, -y or -z turn the part over (--axis=-z: upside down).")]
RotateOpt = Annotated[Optional[float], typer.Option(
    "--rotate", metavar="DEG",
    help="Rotation about the build axis in degrees (counter-clockwise from above).")]
AdaptiveOpt = Annotated[Optional[bool], typer.Option(
    "--adaptive/--uniform", help="Adaptive or uniform layers (default: the preset's).",
    show_default=False)]
StrategyOpt = Annotated[Optional[str], typer.Option(
    "--strategy", metavar="paper|cusp|combined|optimal",
    help="Adaptive strategy: paper, cusp, combined or optimal (least staircase error for a "
    "budget); implies --adaptive.")]
LayersBudgetOpt = Annotated[Optional[int], typer.Option(
    "--layers", metavar="N", show_default=False,
    help="Optimal strategy: at most N layers, least staircase error (implies --strategy "
    "optimal).")]
TimeBudgetOpt = Annotated[Optional[str], typer.Option(
    "--time", metavar="DURATION", show_default=False,
    help="Optimal strategy: least staircase error whose estimated print time fits, e.g. 1h20m, "
    "95m, 1:20 (implies --strategy optimal).")]
MaxCuspOpt = Annotated[Optional[float], typer.Option(
    "--max-cusp", metavar="MM", show_default=False,
    help="Optimal strategy: fewest layers keeping every layer's cusp under MM (with another "
    "budget: a limit on top of it).")]
MaxErrorOpt = Annotated[Optional[float], typer.Option(
    "--max-error", metavar="PCT", show_default=False,
    help="Optimal strategy: fewest layers whose staircase error is under PCT % of the part's "
    "volume.")]
RegionOpt = Annotated[Optional[list[str]], typer.Option(
    "--region", metavar="SPEC", show_default=False,
    help="A tolerance region, e.g. z=20:35,delta=0.02[,max_cusp=..,th_min=..,th_max=..,"
    "box=x0:y0:x1:y1]; repeatable.")]
SupportOpt = Annotated[Optional[str], typer.Option(
    "--support", metavar="off|buildplate|everywhere", show_default=False,
    help="Support under overhangs steeper than support_angle: off, buildplate (columns standing "
    "on the bed, and in the part's holes) or everywhere (also standing on the part).")]
OrientOpt = Annotated[Optional[str], typer.Option(
    "--orient", metavar="auto", show_default=False,
    help="auto: try the six directions (upside down too) and quarter turns, keep the one "
    "needing the least support "
    "(ties: the shortest print); overrides --axis/--rotate.")]
SetOpt = Annotated[Optional[list[str]], typer.Option(
    "--set", metavar="KEY=VALUE", show_default=False,
    help="Any slice setting as key=value (e.g. infill_density=0.2); repeatable.")]

JobsOpt = Annotated[Optional[int], typer.Option(
    "--jobs", "-j", min=1, metavar="N", show_default=False,
    help="Slicing threads (default: the cores; the G-code is the same for any count).")]

DEFAULT_PROFILE = "generic_marlin"
DEFAULT_PRESET = "paper"
ADAPTIVE_STRATEGIES = ("paper", "cusp", "combined", "optimal")


def resolve_settings(profile: str = DEFAULT_PROFILE, preset: str = DEFAULT_PRESET,
                     layer_height: float | None = None, axis: str | None = None,
                     rotate: float | None = None, adaptive: bool | None = None,
                     strategy: str | None = None, regions: list[str] | None = None,
                     sets: list[str] | None = None, support: str | None = None
                     ) -> tuple["PrinterProfile", "SliceSettings"]:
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
                               regions=region_values,
                               support=support.lower() if support else None)
    if not math.isfinite(settings.rotate_deg):
        raise ConfigError(f"--rotate {settings.rotate_deg}: expected an angle in degrees")
    _check_thin_layers(settings)
    budgets = [settings.target_layers, settings.target_time_s, settings.target_cusp,
               settings.target_error_pct]
    if any(b is not None for b in budgets) and settings.strategy != "optimal":
        raise ConfigError(f"--layers, --time, --max-cusp and --max-error are budgets of the "
                          f"optimal strategy, not of '{settings.strategy}'")
    from slicer.limits import check_temperatures

    check_temperatures(settings, printer.machine)  # before any heater is asked
    return printer, settings


def budget_sets(layers: int | None = None, time: str | None = None,
                max_cusp: float | None = None, max_error: float | None = None) -> list[str]:
    """The optimal strategy's budget options as `--set` items (ConfigError on a bad value)."""
    from host.config import ConfigError

    if layers is not None and layers < 1:
        raise ConfigError(f"--layers {layers}: expected at least 1 layer")
    for name, value in (("--max-cusp", max_cusp), ("--max-error", max_error)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} {value:g}: expected a positive number")
    sets = []
    if layers is not None:
        sets.append(f"target_layers={layers}")
    if time is not None:
        sets.append(f"target_time_s={parse_duration(time)}")
    if max_cusp is not None:
        sets.append(f"target_cusp={max_cusp}")
    if max_error is not None:
        sets.append(f"target_error_pct={max_error}")
    if len([s for s in sets if not s.startswith("target_cusp")]) > 1:
        raise ConfigError("--layers, --time and --max-error are budgets of their own: give one "
                          "(--max-cusp may join any)")
    if sets:
        sets.insert(0, "strategy=optimal")
        sets.insert(1, "adaptive=true")
    return sets


def budget_notes(settings, layer_count: int) -> list[str]:
    """One line per optimal-strategy budget the schedule could not keep (for stderr)."""
    wanted = settings.target_layers
    if not (settings.adaptive and settings.strategy == "optimal" and wanted is not None
            and layer_count > wanted):
        return []
    return [f"--layers {wanted}: the part needs at least {layer_count} layers (at most "
            f"th_max {settings.th_max:g} mm each, with a boundary at every flat face and the "
            f"first layer's top); sliced with {layer_count}"]


def parse_duration(text: str) -> float:
    """Seconds in '1h20m', '95m', '45s', '1h', '1:20' (h:mm) or '1:20:30'."""
    import re

    from host.config import ConfigError

    value = text.strip().lower()
    clock = re.fullmatch(r"(\d+):([0-5]\d)(?::([0-5]\d))?", value)
    if clock:
        h, m, s = clock.groups()
        seconds = int(h) * 3600 + int(m) * 60 + int(s or 0)
    else:
        parts = re.fullmatch(r"(?:(\d+(?:\.\d+)?)h)?(?:(\d+(?:\.\d+)?)m)?(?:(\d+(?:\.\d+)?)s)?",
                             value)
        if not value or not parts or not any(parts.groups()):
            raise ConfigError(f"--time '{text}': expected a duration like 1h20m, 95m or 1:20")
        h, m, s = (float(g) if g else 0.0 for g in parts.groups())
        seconds = h * 3600 + m * 60 + s
    if seconds <= 0:
        raise ConfigError(f"--time '{text}': the budget must be longer than nothing")
    return float(seconds)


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


def check_orient(orient: str | None, part=None) -> None:
    """One line for an --orient value other than auto, or for --orient on a G-code `part`
    (sliced already: its orientation is in its moves)."""
    if orient is None:
        return
    from host.config import ConfigError

    if orient.lower() != "auto":
        raise ConfigError(f"--orient '{orient}': expected auto (or --axis/--rotate)")
    from host.files import is_gcode

    if part is not None and is_gcode(part):
        raise ConfigError(f"--orient auto: {part} is G-code, printed as it was sliced "
                          "(orient the STL instead)")


def oriented_settings(stl, settings: "SliceSettings", machine, orient: str | None, mesh=None):
    """`settings` turned to the orientation `--orient auto` chooses (slicer/orient.py), and
    the choice (None when no --orient was given); `mesh` is the STL's, when loaded already."""
    if orient is None:
        return settings, None
    check_orient(orient)
    from slicer.mesh import load_stl
    from slicer.orient import choose_orientation

    choice = choose_orientation(mesh if mesh is not None else load_stl(stl), settings, machine)
    return settings.model_copy(update={"axis": choice.chosen.axis,
                                       "rotate_deg": choice.chosen.rotate_deg}), choice


def orientation_summary(choice) -> dict:
    """The --orient auto choice as the commands report it (in --json as "orientation")."""
    return {"axis": choice.chosen.axis, "rotate_deg": choice.chosen.rotate_deg,
            "support_mm3": round(choice.chosen.support_mm3, 1),
            "chosen_because": choice.describe()}

