"""``harness stream``'s filter flags (--init, --align-s, --adaptive, --stationary-updates),
spelled as ``harness fly``'s, and the navigate() / live_chunks() keywords they give. A
module of its own: the command line registers them at start-up without importing the
pipeline (numpy, pandas)."""
from __future__ import annotations


def add_filter_flags(parser) -> None:
    """``harness stream``'s filter start and noise flags, as ``harness fly`` spells them:
    --init, --align-s, --adaptive, --stationary-updates (loose and tight; live or batch)."""
    from harness.cliargs import add_adaptive_flag, add_init_flags, add_stationary_flag

    add_init_flags(parser, "filter start: truth (default), gnss (airborne, first fix) or "
                           "ground (stationary alignment, needs --align-s); live, the first "
                           "position goes out once the start is computed")
    add_adaptive_flag(parser)
    add_stationary_flag(parser)


def nav_options(args, build: bool = True) -> dict | None:
    """{"init": ..., "options": FilterOptions | None} from :func:`add_filter_flags`'s flags
    (checked before anything flies; {} for the defaults), for navigate() and live_chunks().
    ``build=False``: the checks only (None after them), without importing the filter: the
    live stream's sender checks the flags, its pipeline process builds the options."""
    import math

    init = getattr(args, "init", "truth")
    align_s = getattr(args, "align_s", None)
    adaptive, stationary = getattr(args, "adaptive", False), getattr(args, "stationary_updates",
                                                                      False)
    if init == "truth" and align_s is None and not adaptive and not stationary:
        return {}
    if getattr(args, "from_dir", None):
        raise ValueError("--init / --align-s / --adaptive / --stationary-updates: a replay "
                         "(--from) streams the run folder as it was computed")
    from harness.nav.scheme_names import UNFILTERED_SCHEMES, check_scheme_name

    if check_scheme_name(args.scheme) in UNFILTERED_SCHEMES:
        raise ValueError(f"--init {init} / --align-s / --adaptive / --stationary-updates: "
                         f"scheme {args.scheme!r} has no filter; use loose or tight")
    if init == "ground" and align_s is None:
        raise ValueError("--init ground needs --align-s (the time stationary on the runway "
                         "from the start, e.g. 300 for ground_align_takeoff)")
    if align_s is not None and not (math.isfinite(align_s) and align_s > 0):
        raise ValueError(f"--align-s {align_s!r}: expected a number of seconds > 0")
    if not build:
        return None
    from harness.cliargs import adaptive_options
    from harness.nav.constraints import ConstraintOptions
    from harness.nav.filter import FilterOptions

    return {"init": init, "options": FilterOptions(
        align_s=align_s or 0.0, adaptive=adaptive_options(args),
        constraints=ConstraintOptions(stationary=stationary))}
