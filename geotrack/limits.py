"""What geotrack refuses up front: parameter domains, upper limits and the memory budget.

Every configuration object (:class:`~geotrack.config.PlanConfig`,
:class:`~geotrack.closedloop.SimConfig`, :class:`~geotrack.experiments.montecarlo.RunSpec`,
:class:`~geotrack.experiments.scenarios.ScenarioParams`) checks its fields with
:func:`check_number` / :func:`check_integer` when it is made, so the library,
the command line and ``montecarlo --set`` give the same message; the command
line shows the same limits in ``--help``.

The memory budget (default 4 GiB) is read in one place, :func:`memory_budget`:
the environment variable ``GEOTRACK_MEMORY_BUDGET`` (bytes, or with a unit:
``512M``, ``8G``, ``1.5GiB``) overrides it. Work whose estimated peak memory
exceeds it is refused before it starts (:func:`check_memory`), with a message
saying what fits.
"""

from __future__ import annotations

import math
import numbers
import os
import re

from geotrack.errors import InputError, fmt_number

#: Environment variable overriding the memory budget.
MEMORY_BUDGET_ENV = "GEOTRACK_MEMORY_BUDGET"
#: Default memory budget (bytes): 4 GiB.
DEFAULT_MEMORY_BUDGET_BYTES = 4 * 2**30

#: Smallest orbit radius (m): no fixed-wing UAV loiters on a tighter circle.
MIN_RADIUS_M = 10.0
#: Largest orbit radius, search radius and target-region radius (m).
MAX_RADIUS_M = 10_000.0
#: Largest orbit clearance over buildings and terrain (m).
MAX_CLEARANCE_M = 2_000.0
#: Largest orbit altitude magnitude (m, above the ground or sea level).
MAX_ALTITUDE_M = 20_000.0
#: Longest sensor range (m): far beyond any orbit's slant range (its square stays finite).
MAX_SENSOR_RANGE_M = 100_000.0
#: Largest target height above the ground (m).
MAX_TARGET_HEIGHT_M = 1_000.0
#: Most orbit waypoints (a 0.1 degree step).
MAX_N_THETA = 3_600
#: Most target-region samples, roof samples and per-waypoint re-samples.
MAX_SAMPLES = 1_000_000
#: Most line-search steps of the paper's method.
MAX_STEPS = 10_000
#: Largest airspeed and climb rate (m/s) a UAV type may declare.
MAX_AIRSPEED_MPS = 200.0
#: Longest closed-loop mission (s): one day.
MAX_DURATION_S = 86_400.0
#: Longest closed-loop time step (s).
MAX_DT_S = 60.0
#: Most closed-loop time steps (duration / dt).
MAX_SIM_STEPS = 2_000_000

_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
_SIZE = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*([KMGT]?)(?:I?B)?\s*$", re.IGNORECASE)


def configured_budget() -> int:
    """The memory budget asked for (bytes): ``GEOTRACK_MEMORY_BUDGET`` when set, else 4 GiB.

    Raises
    ------
    InputError
        ``GEOTRACK_MEMORY_BUDGET`` is not a size such as ``4G`` or ``500000000``.
    """
    text = os.environ.get(MEMORY_BUDGET_ENV, "").strip()
    if not text:
        return DEFAULT_MEMORY_BUDGET_BYTES
    m = _SIZE.match(text)
    size = float(m.group(1)) * _UNITS[m.group(2).upper()] if m else 0.0
    if not (m and math.isfinite(size) and size >= 1):
        raise InputError(
            f"{MEMORY_BUDGET_ENV}={text!r}: expected a memory size such as 4G, 512M or 1000000000"
        )
    return int(size)


def address_space_left() -> int | None:
    """Bytes this process may still map under its address-space limit (``ulimit -v``,
    ``RLIMIT_AS``, as on many cluster nodes); None without a limit.

    The libraries geotrack loads reserve far more address space than they use
    (GDAL, Open3D and Embree's thread pools: about 2 GB mapped for 0.3 GB
    resident once a map is read), so under such a limit the address space, not
    the memory, runs out first.
    """
    try:
        import resource
    except ImportError:  # not a POSIX system
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            mapped = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        mapped = 0
    return max(int(soft) - mapped, 0)


def memory_budget() -> int:
    """The memory budget (bytes): :func:`configured_budget`, or the address space left
    (:func:`address_space_left`) when that is less.

    Returns
    -------
    int
        Bytes (>= 0).

    Raises
    ------
    InputError
        ``GEOTRACK_MEMORY_BUDGET`` is not a size such as ``4G`` or ``500000000``.
    """
    budget = configured_budget()
    left = address_space_left()
    return budget if left is None else min(budget, left)


def budget_note() -> str:
    """Where the budget of :func:`memory_budget` comes from, for messages: the variable
    that sets it, or the address-space limit that leaves less."""
    left = address_space_left()
    if left is not None and left < configured_budget():
        import resource

        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
        return (
            f"(the address space left under this process's limit, ulimit -v, of "
            f"{format_bytes(limit)}; the libraries reserve some of it)"
        )
    return f"(set {MEMORY_BUDGET_ENV} to change it)"


def format_bytes(n: float) -> str:
    """``n`` bytes for people: ``"3.2 GiB"``, ``"512 MiB"``, ``"12 kiB"``."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check_memory(
    need_bytes: float, what: str, fits: str = "", params: tuple[str, ...] = ()
) -> None:
    """Refuse work whose estimated peak memory exceeds :func:`memory_budget`.

    Parameters
    ----------
    need_bytes : float
        Estimated peak memory (bytes).
    what : str
        What needs it, for the message (``"n_theta=3600 x n_ground=100000"``).
    fits : str
        What would fit, for the message (``"at most n_ground=7500"``).
    params : tuple of str
        Parameters the message names (``InputError.params``).

    Raises
    ------
    InputError
        ``need_bytes`` > the budget.
    """
    budget = memory_budget()
    if need_bytes > budget:
        hint = f"; {fits}" if fits else ""
        raise InputError(
            f"{what} needs about {format_bytes(need_bytes)} of memory, more than the budget of "
            f"{format_bytes(budget)} {budget_note()}{hint}",
            params=params,
        )


def check_number(
    name: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    optional: bool = False,
    where: str = "",
) -> None:
    """Refuse a parameter that is not a finite real number in ``[low, high]``.

    Parameters
    ----------
    name : str
        Parameter name, used in the message and in ``InputError.params``.
    value : object
        The value.
    low, high : float, optional
        Bounds (inclusive, unless ``low_open``).
    low_open : bool
        Exclude ``low`` itself.
    optional : bool
        Accept ``None``.
    where : str
        Prefix of the message (``"config: "``).

    Raises
    ------
    InputError
        ``"<where><name> must be ... , got <value>"``.
    """
    if value is None and optional:
        return
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    x = float(value) if ok else math.nan  # type: ignore[arg-type]
    ok = ok and math.isfinite(x)
    ok = ok and (low is None or (x > low if low_open else x >= low))
    ok = ok and (high is None or x <= high)
    if not ok:
        raise InputError(
            f"{where}{name} must be {' and '.join(['finite', *_bounds(low, high, low_open)])}, "
            f"got {_shown(value)}",
            params=(name,),
        )


def check_integer(
    name: str,
    value: object,
    *,
    low: int | None = None,
    high: int | None = None,
    where: str = "",
) -> None:
    """Refuse a parameter that is not an integer in ``[low, high]`` (see :func:`check_number`)."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    ok = ok and (low is None or value >= low) and (high is None or value <= high)  # type: ignore[operator]
    if not ok:
        raise InputError(
            f"{where}{name} must be an integer {' and '.join(_bounds(low, high, False))}, "
            f"got {_shown(value)}",
            params=(name,),
        )


def check_choice(name: str, value: object, choices: tuple, *, where: str = "") -> None:
    """Refuse a parameter that is not one of ``choices``."""
    if value not in choices:
        raise InputError(
            f"{where}{name} must be one of {', '.join(map(str, choices))}, got {_shown(value)}",
            params=(name,),
        )


def _bounds(low: float | None, high: float | None, low_open: bool) -> list[str]:
    """The bounds for a message: ``["> 0", "<= 10000"]``."""
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {fmt_number(low)}")
    if high is not None:
        parts.append(f"<= {fmt_number(high)}")
    return parts


def _shown(value: object) -> str:
    """A value for a message: numbers rounded, anything else as its repr (shortened)."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return fmt_number(float(value))
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
